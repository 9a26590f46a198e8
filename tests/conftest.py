"""Shared fixtures."""

from __future__ import annotations

import pytest

from nova_data.contract import Contract, load_contract


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """Tests keep their table indexes out of the user's ~/.cache (workers inherit it)."""
    import os

    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg-cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old


@pytest.fixture(scope="session")
def contract() -> Contract:
    """The contract a default build writes (v4: no optional column family)."""
    from nova_data.records import RecordConfig

    return load_contract(RecordConfig().contract_version)


# ---- synthetic town fixtures (small: short scenes, reduced images) ------------------------
from pathlib import Path  # noqa: E402

from nova_data.town.config import TownConfig  # noqa: E402

# Busy enough that every scene has annotated boxes in CAM_FRONT's view.
SMALL_TOWN = TownConfig(
    scene_duration_s=5.0,
    image_size=(800, 450),
    waymo_image_size=(480, 320),
    vehicles=25,
    parked_per_road=5.0,
    camera_hz=6.0,
)


@pytest.fixture(scope="session")
def small_town_config() -> TownConfig:
    return SMALL_TOWN


@pytest.fixture(scope="session")
def nuscenes_root(tmp_path_factory) -> Path:
    """A one-scene nuScenes export of the small town, seed 0."""
    from nova_data.town.export.nuscenes_export import export_nuscenes

    return export_nuscenes(tmp_path_factory.mktemp("nus") / "nuscenes", SMALL_TOWN, 0, 1)


@pytest.fixture(scope="session")
def waymo_root(tmp_path_factory) -> Path:
    """A one-segment Waymo export of the small town (3 s), seed 0."""
    from dataclasses import replace

    from nova_data.town.export.waymo_export import export_waymo

    config = replace(SMALL_TOWN, scene_duration_s=3.0)
    return export_waymo(tmp_path_factory.mktemp("wod") / "waymo", config, 0, 1)


@pytest.fixture(scope="session")
def av2_root(tmp_path_factory) -> Path:
    """A two-log AV2 Sensor export of the small town (4 s, ring cameras 320x242), seed 0:
    ``sensor/val/<log_id>``."""
    from dataclasses import replace

    from nova_data.town.export.av2_export import export_av2

    config = replace(SMALL_TOWN, scene_duration_s=4.0, av2_image_size=(320, 242))
    return export_av2(tmp_path_factory.mktemp("av2") / "av2", config, 0, 2)


@pytest.fixture(scope="session")
def py123d_pair(tmp_path_factory) -> tuple[Path, Path]:
    """(nuScenes dataroot, py123d data root): a two-scene six-camera nuScenes export of the
    small town (6 s, official names scene-0061 / scene-0103: mini_train and mini_val) and
    py123d's own conversion of it (its venv, tests/py123d/convert.py; skipped without)."""
    from dataclasses import replace

    from nova_data.town.export.nuscenes_export import export_nuscenes
    from tests.devkit_run import run_venv_script
    from tests.paths import PY123D_SCRIPTS

    tmp = tmp_path_factory.mktemp("py123d")
    config = replace(SMALL_TOWN, scene_duration_s=6.0, cameras="all", image_size=(400, 225))
    root = export_nuscenes(tmp / "nuscenes", config, 0, 2)
    run_venv_script("NOVA_PY123D_PYTHON", PY123D_SCRIPTS / "convert.py", root, tmp / "py123d")
    return root, tmp / "py123d"


@pytest.fixture(scope="session")
def py123d_av2_pair(tmp_path_factory) -> tuple[Path, Path]:
    """(AV2 root, py123d data root): a one-log AV2 export of the small town with all nine
    cameras (py123d's AV2 converter needs them; 3 s, 160x121) and py123d's conversion."""
    from dataclasses import replace

    from nova_data.town.export.av2_export import export_av2
    from tests.devkit_run import run_venv_script
    from tests.paths import PY123D_SCRIPTS

    tmp = tmp_path_factory.mktemp("py123d_av2")
    config = replace(SMALL_TOWN, scene_duration_s=3.0, av2_image_size=(160, 121), cameras="all")
    root = export_av2(tmp / "av2", config, 0, 1)
    script = PY123D_SCRIPTS / "convert.py"
    run_venv_script("NOVA_PY123D_PYTHON", script, root, tmp / "py123d", "av2-sensor")
    return root, tmp / "py123d"


@pytest.fixture(scope="session")
def nuscenes_root3(tmp_path_factory) -> Path:
    """A three-scene, 3 s nuScenes export of the small town (for builds and datasets)."""
    from dataclasses import replace

    from nova_data.town.export.nuscenes_export import export_nuscenes

    config = replace(SMALL_TOWN, scene_duration_s=3.0, camera_hz=2.0, image_size=(480, 270))
    return export_nuscenes(tmp_path_factory.mktemp("nus3") / "nuscenes", config, 0, 3)


@pytest.fixture(scope="session")
def small_record_config():
    """Reduced depth and map sizes: the same code paths, faster tests."""
    from nova_data.features.depth import DepthConfig
    from nova_data.features.map_raster import MapRasterConfig
    from nova_data.records import RecordConfig

    return RecordConfig(
        image_size=(64, 64),
        depth=DepthConfig(width=320, height=180),
        map=MapRasterConfig(size_px=64),
    )


@pytest.fixture(scope="session")
def built_dataset(nuscenes_root3, small_record_config, tmp_path_factory) -> Path:
    from nova_data.build import BuildConfig, build_shards

    out = tmp_path_factory.mktemp("built") / "ds"
    cfg = BuildConfig(
        out=out,
        source="nuscenes",
        root=nuscenes_root3,
        record=small_record_config,
        # Every scene in train, one shard: the layout tests below count on it (the
        # official split of the town's names is tested in test_town_nuscenes.py).
        split_by="log-hash",
        val_fraction=0.0,
        row_group_size=3,
    )
    result = build_shards(cfg)
    assert not result.errors and not result.failed
    return out


@pytest.fixture(scope="session")
def town_shards(tmp_path_factory, small_record_config) -> Path:
    """build-shards' default source: two 2 s drives of the default town."""
    from nova_data.build import BuildConfig, build_shards

    out = tmp_path_factory.mktemp("lights") / "town"
    result = build_shards(
        BuildConfig(
            out=out,
            source_options={"scenes": 2, "duration_s": 2.0},
            record=small_record_config,
        )
    )
    assert not result.errors and not result.failed
    return out


VECTOR_TOML = """
[record]
image_size = [64, 64]

[depth]
width = 320
height = 180

[map_vectors]
range_x_m = 25.0
points = 12
max_lane_centerline = 40
"""


@pytest.fixture(scope="session")
def vector_build(nuscenes_root, tmp_path_factory):
    """The one-scene export built with --map-vectors and a [map_vectors] table (CLI)."""
    from click.testing import CliRunner
    from nova_data_cli.main import cli

    tmp = tmp_path_factory.mktemp("vec")
    (tmp / "record.toml").write_text(VECTOR_TOML)
    out = tmp / "out"
    args = ["build-shards", "--root", str(nuscenes_root), "--out", str(out)]
    args += ["--config", str(tmp / "record.toml"), "--map-vectors", "--workers", "1"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    return out
