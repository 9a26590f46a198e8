"""Configuration of the synthetic town: world layout, traffic, sensors, export."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, setting

__all__ = [
    "CAMERA_SETS",
    "DRIVE_REVISION",
    "LOCATIONS",
    "THREE_WAY_CONTROLS",
    "LocationSpec",
    "TownConfig",
    "build_town_config",
    "town_with_grid",
]

# Bumped whenever the same config and seed drive or look differently (a driver rule or what
# the sensors render changed), so a town synthesised by an older version is never reused
# from a cache folder (build.py).
# 2: stop signs are held for stop_sign_wait_s (3 s) instead of 1 s.
# 3: traffic-signal heads are rendered (town/world/signals.py), and the map's lights hang there.
# 4: the nuScenes export's CAN bus on the tables' clock with every message type, boxes
#    that enclose their points, whole instance chains, official scene names, shared map
#    nodes.
# 5: the export writes town.json (the ego box, each key frame's light ahead), which the
#    town source reads instead of generating the town in every worker.
# 6: drivers keep clear of where a walking pedestrian will be over the next 2 s (they
#    stopped with the bumper over a crossing a pedestrian was walking into: the logged
#    expert touched pedestrians).
DRIVE_REVISION = 6

THREE_WAY_CONTROLS = ("stop_sign", "traffic_light")
# front: CAM_FRONT (Waymo: FRONT) alone; all: nuScenes' six cameras, Waymo's five.
CAMERA_SETS = ("front", "all")


@dataclass(frozen=True)
class LocationSpec:
    """A real nuScenes location the town is written under, with its real calibration.

    Calibration values are nuScenes' own (see shared/reference/nuscenes-format.md): the
    synthetic camera and LiDAR sit where the real ones do, so converters see real numbers.
    """

    name: str
    log_prefix: str
    drive_on_left: bool
    canvas_edge_m: tuple[float, float]
    map_png_hash: str
    cam_translation: tuple[float, float, float]
    cam_rotation_wxyz: tuple[float, float, float, float]
    cam_fx: float
    cam_cx: float
    cam_cy: float
    lidar_translation: tuple[float, float, float]


_BOSTON_CAM_Q = (0.5077241387638071, -0.4973392230703816, 0.49837167536166627, -0.4964832014373754)

LOCATIONS: dict[str, LocationSpec] = {
    "boston-seaport": LocationSpec(
        "boston-seaport",
        "n008",
        False,
        (2979.5, 2118.1),
        "36092f0b03a857c6a3403e25b4b7aab3",
        (1.72200568478, 0.00475453292289, 1.49491291905),
        _BOSTON_CAM_Q,
        1252.8131021185304,
        826.588114781398,
        469.9846626224581,
        (0.985793, 0.0, 1.84019),
    ),
    "singapore-onenorth": LocationSpec(
        "singapore-onenorth",
        "n015",
        True,
        (1585.6, 2025.0),
        "53992ee3023e5494b90c316c183be829",
        (1.70079118954, 0.0159456324149, 1.51095763913),
        _BOSTON_CAM_Q,
        1266.417203046554,
        816.2670197447984,
        491.50706579294757,
        (0.943713, 0.0, 1.84023),
    ),
}


@dataclass(frozen=True)
class TownConfig:
    """Everything that shapes a synthetic drive. Same config + seed = same bytes.

    Attributes:
        grid: intersections along x and y.
        block_m: (min, max) spacing between neighbouring intersections, m.
        scene_duration_s: length of each exported scene, s (nuScenes scenes are ~20 s).
        location: nuScenes location name (sets calibration, traffic side, map file name).
        vehicles: moving vehicles besides the ego.
        pedestrians: pedestrians (each crosses at a crosswalk).
        parked_per_road: mean parked cars per road.
        image_size: (width, height) of the nuScenes camera, px (the real one is 1600x900).
        waymo_image_size: (width, height) of the Waymo FRONT camera, px (real: 1920x1280).
        av2_image_size: (width, height) of the AV2 ring cameras, px (real: 2048x1550;
            ring_front_center is 1550x2048).
        camera_hz: camera rate (nuScenes CAM_FRONT runs at 12 Hz).
        lidar_hz: LiDAR rate (20 Hz for nuScenes).
        route_length_m: (min, max) length of the ego's planned route, m.
        ego_drift_m: largest sideways push of the expert ego, m (0 = none): recovery data
            for training policies (town.world.drift); the world's other draws stay the same.
        stop_sign_wait_s: how long every driver holds its full stop at a stop sign before
            it may take the junction, s. 3 s rather than a bare 1 s: records are 2 Hz key
            frames, so the stop is 6 frames, not 2, of a scene a memoryless policy sees
            both while waiting and while pulling away (docs/experiments/scoring-studies.md).
        three_way_control: what controls 3-way junctions: "stop_sign" (the default) or
            "traffic_light". 4-way junctions always get lights and bends nothing. Lights
            at 3-way junctions make a training town where most routes meet a light
            (docs/cli-build-shards.md); the town's geometry and every random draw stay
            the same, since the control draws nothing.
        lidar_sweep_files: render and write the point files of the LiDAR sweeps between
            key frames (nuScenes export). False writes only the key frames' files and
            keeps every sweep's sample_data and ego_pose row, as nuScenes' own
            "Keyframe blobs" download does: the 20 Hz pose track is whole, and a
            reader that asks for a sweep's points gets a missing-file error naming it.
            build-shards synthesises its town so unless it accumulates sweeps (9 in 10
            LiDAR renders and ~90 % of the source's bytes are sweeps it never reads).
        cameras: "front" writes CAM_FRONT (Waymo: FRONT) alone; "all" writes nuScenes'
            six cameras (town/render/surround.py: real calibrations) or Waymo's five, each at
            ``image_size`` / ``waymo_image_size``, scaled as CAM_FRONT is.
    """

    grid: tuple[int, int] = setting(
        (3, 3), "Junctions along x and y (4-way ones get traffic lights).", low=2, cli=None
    )
    block_m: tuple[float, float] = (90.0, 130.0)
    # Declared settings (settings.py): checked by check_declared; those with a command-line
    # form are `nova-data synth`'s options (help there; the others' meaning is above).
    scene_duration_s: float = setting(
        20.0, "Seconds per scene.", low=1.0, cli=CliForm(flag="--duration")
    )
    location: str = setting(
        "boston-seaport",
        "nuScenes location (calibration, traffic side, map name).",
        choices=tuple(sorted(LOCATIONS)),
    )
    vehicles: int = setting(10, "Moving vehicles besides the ego.", low=0)
    pedestrians: int = setting(8, "Pedestrians crossing at crosswalks.", low=0)
    parked_per_road: float = setting(
        2.0, "Mean parked cars per road.", low=0.0, cli=CliForm(flag="--parked")
    )
    # Up to 8192 px a side: a 1600x900 frame is 4 MB of pixels, a 8192 x 8192 one 200 MB.
    image_size: tuple[int, int] = setting(
        (1600, 900), "nuScenes camera (width, height), px.", low=16, high=8192, cli=None
    )
    waymo_image_size: tuple[int, int] = setting(
        (1920, 1280), "Waymo FRONT camera (width, height), px.", low=16, high=8192, cli=None
    )
    av2_image_size: tuple[int, int] = setting(
        (2048, 1550),
        "AV2 ring cameras (width, height), px; ring_front_center is portrait (height, width).",
        low=16,
        high=8192,
        cli=None,
    )
    camera_hz: float = setting(
        12.0, "nuScenes CAM_FRONT rate (key frames stay at 2 Hz).", low=2.0, high=12.0
    )
    lidar_hz: float = 20.0
    route_length_m: tuple[float, float] = (150.0, 260.0)
    lane_width_m: float = 3.5
    shoulder_m: float = 2.5
    speed_limit_mps: float = 11.0
    ego_drift_m: float = setting(
        0.0, "Largest sideways push of the ego, m (0 = none).", low=0.0, high=2.0, cli=None
    )
    stop_sign_wait_s: float = setting(3.0, "", low=0.0, cli=None)
    three_way_control: str = setting(
        "stop_sign", "What controls 3-way junctions.", choices=THREE_WAY_CONTROLS, cli=None
    )
    lidar_sweep_files: bool = True
    cameras: str = setting(
        "front",
        "front: CAM_FRONT (Waymo: FRONT) alone; all: nuScenes' six cameras with real "
        "calibrations, or Waymo's five.",
        choices=CAMERA_SETS,
    )

    def __post_init__(self) -> None:
        # Location, duration, traffic, camera rate, cameras, drift, stop wait, 3-way control.
        check_declared(self)

    @property
    def spec(self) -> LocationSpec:
        return LOCATIONS[self.location]

    def to_dict(self) -> dict:
        return asdict(self)


def grid_roads(grid: tuple[int, int]) -> int:
    """Roads of a full ``grid`` of junctions (before the generator removes any)."""
    nx, ny = grid
    return nx * (ny - 1) + ny * (nx - 1)


def town_with_grid(config: TownConfig, grid: tuple[int, int]) -> TownConfig:
    """``config`` on a ``grid`` of junctions, its moving traffic scaled with the full
    grid's road count so that a bigger town is as busy per road as ``config``'s."""
    scale = grid_roads(grid) / grid_roads(config.grid)
    return replace(
        config,
        grid=grid,
        vehicles=round(config.vehicles * scale),
        pedestrians=round(config.pedestrians * scale),
    )


def build_town_config(
    grid: tuple[int, int],
    duration_s: float,
    drift_m: float,
    three_way: str,
    *,
    sweep_files: bool = True,
    cameras: str = "front",
) -> TownConfig:
    """The town build-shards' town source synthesises (its options, town/source.py):
    ``grid`` junctions, scenes of ``duration_s`` s, recovery pushes of ``drift_m`` m,
    ``three_way`` control; the camera at the 2 Hz key rate, since records use key frames
    only; ``sweep_files`` False writes no LiDAR sweep files between key frames
    (``TownConfig.lidar_sweep_files``: for a build that accumulates none); ``cameras``
    "all" writes the surround cameras (for a build that reads one of them). Neither of
    these two changes the town, its drives or its lights."""
    return replace(
        town_with_grid(TownConfig(), tuple(grid)),
        scene_duration_s=duration_s,
        camera_hz=2.0,
        ego_drift_m=drift_m,
        three_way_control=three_way,
        lidar_sweep_files=sweep_files,
        cameras=cameras,
    )
