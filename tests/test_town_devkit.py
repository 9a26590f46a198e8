"""Conformance: the official nuscenes-devkit loads the synthetic export.

The devkit pins numpy < 2, so it lives in its own virtual environment (``make test``
builds ``.venv-devkit`` and points NOVA_DEVKIT_PYTHON at its interpreter). Without that
variable the test is skipped with a reason; with it set to a missing interpreter it fails.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent / "devkit" / "check_nuscenes.py"


@pytest.fixture(scope="module")
def devkit_report(nuscenes_root) -> dict:
    python = os.environ.get("NOVA_DEVKIT_PYTHON")
    if not python:
        pytest.skip("NOVA_DEVKIT_PYTHON is not set (make test sets it up)")
    assert Path(python).exists(), f"NOVA_DEVKIT_PYTHON={python} does not exist"
    out = subprocess.run(
        [python, str(SCRIPT), str(nuscenes_root), "v1.0-mini", "boston-seaport"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_nuscenes_map_and_can_bus_load(devkit_report):
    r = devkit_report
    assert r["scenes"] == 1 and r["samples"] == 11 and r["annotations"] > 0
    assert r["can_pose"] > 0 and r["can_vehicle_monitor"] > 0 and r["can_steeranglefeedback"] > 0


def test_get_map_mask_sees_the_road_under_the_ego(devkit_report):
    r = devkit_report
    assert r["mask_shape"] == [6, 256, 256]
    assert r["ego_on_drivable"] == 1 and r["ego_on_lane"] == 1
    assert 0.05 < r["mask_fraction"]["drivable_area"] < 0.9
    assert r["mask_fraction"]["walkway"] > 0


def test_devkit_projected_box_points_fall_on_the_box(devkit_report):
    r = devkit_report
    assert r["projected_points"] > 1000
    assert r["box_points"] > 20, "no annotated box fully in CAM_FRONT"
    assert r["box_points_in_box_image"] > 0.98
