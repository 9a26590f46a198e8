"""The hf export trains in TRL's SFTTrainer as it is: tiny LLaVA-style and Qwen2-VL-style
models built locally (tests/trainers/sft_tiny.py, run in the trainers venv, .venv-trl)
take a few steps on the camera view alone and on camera, map and depth together; the
processors count one image token per image (the check an export with a literal
``<image>`` in its text failed: "Found total 4 <image> tokens and 2 images")."""

from __future__ import annotations

import json

import pytest

from nova_data.export.run import ExportConfig, export
from tests.devkit_run import run_venv_script
from tests.paths import TRAINER_SCRIPTS


@pytest.mark.slow
@pytest.mark.parametrize("model", ["llava", "qwen2vl"])
@pytest.mark.parametrize("views", [("camera",), ("camera", "map", "depth")])
def test_trl_sft_trains_on_the_hf_export(built_dataset, views, model, tmp_path):
    out = tmp_path / "hf"
    export(ExportConfig(shards=built_dataset, out=out, to="hf", views=views))
    stdout = run_venv_script(
        "NOVA_TRL_PYTHON", TRAINER_SCRIPTS / "sft_tiny.py", out, tmp_path / "run", 3, model
    )
    result = json.loads(stdout.strip().splitlines()[-1])
    assert result["steps"] == 3 and len(result["losses"]) == 3
    assert result["images_per_example"] == [len(views)]
