"""The five nuScenes cameras beside CAM_FRONT, with real calibrations, for ``cameras="all"``.

Values are the calibrated_sensor rows of nuScenes' n015 (Singapore) rig as the v1.0-mini
scenes carry them (translation m in the ego frame, rotation [w, x, y, z] ego_from_camera,
fx = fy, cx, cy at 1600x900): the town writes them for both locations; CAM_FRONT keeps its
location's own calibration (config.LocationSpec).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CAMERA_CHANNELS", "SURROUND", "CameraCalibration"]


@dataclass(frozen=True)
class CameraCalibration:
    translation: tuple[float, float, float]
    rotation_wxyz: tuple[float, float, float, float]
    fx: float
    cx: float
    cy: float


# The six channels in the order the devkit lists them.
CAMERA_CHANNELS = (
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK_RIGHT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_FRONT_LEFT",
)

SURROUND: dict[str, CameraCalibration] = {
    "CAM_FRONT_LEFT": CameraCalibration(
        (1.52387798135, 0.494631336551, 1.50932822144),
        (0.6757265034669446, -0.6736266522251881, 0.21214015046209478, -0.21122827103904068),
        1272.5979470598488,
        826.6154927353808,
        479.75165386361925,
    ),
    "CAM_FRONT_RIGHT": CameraCalibration(
        (1.5508477543, -0.493404796419, 1.49574800619),
        (0.2060347966337182, -0.2026940577919598, 0.6824507824531167, -0.6713610884174485),
        1260.8474446004698,
        807.968244525554,
        495.3344268742088,
    ),
    "CAM_BACK": CameraCalibration(
        (0.0283260309358, 0.00345136761476, 1.57910346144),
        (0.5037872666382278, -0.49740249788611096, -0.4941850223835201, 0.5045496097725578),
        809.2209905677063,
        829.2196003259838,
        481.77842384512485,
    ),
    "CAM_BACK_LEFT": CameraCalibration(
        (1.03569100218, 0.484795032713, 1.59097014818),
        (0.6924185592174665, -0.7031619420114925, -0.11648342771943819, 0.11203317912370753),
        1256.7414812095406,
        792.1125740759628,
        492.7757465151356,
    ),
    "CAM_BACK_RIGHT": CameraCalibration(
        (1.0148780988, -0.480568219723, 1.56239545128),
        (0.12280980120078765, -0.132400842670559, -0.7004305821388234, 0.690496031265798),
        1259.5137405846733,
        807.2529053838625,
        501.19579884916527,
    ),
}
