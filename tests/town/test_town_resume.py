"""A killed synthesis resumes at its unfinished scenes and ends byte-identical."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import pytest

from nova_data.town.export import nuscenes_export, waymo_export
from tests.build_helpers import kill_after_first_scene_then_resume, tree_digest

SYNTH = [sys.executable, "-m", "nova_data_cli.main", "synth"]


# Light traffic, 1 s scenes, small images: what is tested is the bookkeeping, not the
# rendering, so each scene renders in well under a second.
TINY = {
    "scene_duration_s": 1.0,
    "image_size": (160, 90),
    "waymo_image_size": (160, 96),
    "vehicles": 2,
    "pedestrians": 1,
    "parked_per_road": 0.5,
}


class _KilledError(RuntimeError):
    pass


def _job_failing_at(job, bad: int, ran: list[int]):
    """``job``, recording each scene it runs; it raises at scene ``bad`` (a kill)."""

    def wrapped(ctx, i):
        if i == bad:
            raise _KilledError(f"scene {i}")
        ran.append(i)
        return job(ctx, i)

    return wrapped


@pytest.mark.parametrize(
    ("module", "job_name", "export"),
    [
        (nuscenes_export, "_scene_job", nuscenes_export.export_nuscenes),
        (waymo_export, "_segment_job", waymo_export.export_waymo),
    ],
    ids=["nuscenes", "waymo"],
)
@pytest.mark.slow
def test_an_export_that_died_at_scene_1_renders_only_scene_1_again(
    module, job_name, export, small_town_config, tmp_path, monkeypatch
):
    config = replace(small_town_config, **TINY)
    job = getattr(module, job_name)
    whole = export(tmp_path / "whole", config, 0, 2)

    out, ran = tmp_path / "out", []
    monkeypatch.setattr(module, job_name, _job_failing_at(job, 1, ran))
    with pytest.raises(_KilledError):
        export(out, config, 0, 2)
    assert ran == [0] and not out.exists()
    partial = tmp_path / "out.partial"
    assert [p.name for p in (partial / ".state" / "scenes").iterdir()] == ["000000.json"]

    ran.clear()
    monkeypatch.setattr(module, job_name, _job_failing_at(job, -1, ran))
    export(out, config, 0, 2)
    assert ran == [1]
    assert not partial.exists() and not (out / ".state").exists()
    assert tree_digest(out) == tree_digest(whole)


@pytest.mark.slow
def test_a_partial_left_with_other_settings_is_discarded(small_town_config, tmp_path, monkeypatch):
    config = replace(small_town_config, **TINY)
    job, ran = nuscenes_export._scene_job, []
    monkeypatch.setattr(nuscenes_export, "_scene_job", _job_failing_at(job, 1, ran))
    with pytest.raises(_KilledError):
        nuscenes_export.export_nuscenes(tmp_path / "out", config, 0, 2)
    ran.clear()
    monkeypatch.setattr(nuscenes_export, "_scene_job", _job_failing_at(job, -1, ran))
    # Another seed is another town: scene 0's saved rows must not be reused.
    out = nuscenes_export.export_nuscenes(tmp_path / "out", config, 1, 2)
    assert ran == [0, 1]
    fresh = nuscenes_export.export_nuscenes(tmp_path / "fresh", config, 1, 2)
    assert tree_digest(out) == tree_digest(fresh)


@pytest.mark.slow
def test_synth_killed_by_sigkill_resumes_with_the_same_command(tmp_path):
    args = ["--scenes", "3", "--duration", "1", "--image-size", "160x90", "--workers", "1"]
    args += ["--vehicles", "2", "--pedestrians", "1", "--parked", "0.5"]
    whole = tmp_path / "whole"
    done = subprocess.run([*SYNTH, "--out", str(whole), *args], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr

    out = tmp_path / "out"
    scenes_done = tmp_path / "out.partial" / ".state" / "scenes"
    command = [*SYNTH, "--out", str(out), *args]
    again = kill_after_first_scene_then_resume(command, scenes_done, out, expect_mark=True)
    assert again.returncode == 0, again.stderr
    assert "resuming" in again.stderr
    assert tree_digest(out) == tree_digest(whole)


@pytest.mark.slow
def test_a_damaged_scene_marker_is_rendered_again(small_town_config, tmp_path, monkeypatch):
    """A scene whose done marker does not read back whole (here cut short) is not
    trusted: it is rendered again, and the result is the uninterrupted run's."""
    config = replace(small_town_config, **TINY)
    job, ran = nuscenes_export._scene_job, []
    whole = nuscenes_export.export_nuscenes(tmp_path / "whole", config, 0, 2)
    monkeypatch.setattr(nuscenes_export, "_scene_job", _job_failing_at(job, 1, ran))
    with pytest.raises(_KilledError):
        nuscenes_export.export_nuscenes(tmp_path / "out", config, 0, 2)
    marker = tmp_path / "out.partial" / ".state" / "scenes" / "000000.json"
    marker.write_text(marker.read_text()[:-20])
    ran.clear()
    monkeypatch.setattr(nuscenes_export, "_scene_job", _job_failing_at(job, -1, ran))
    out = nuscenes_export.export_nuscenes(tmp_path / "out", config, 0, 2)
    assert ran == [0, 1]
    assert tree_digest(out) == tree_digest(whole)
