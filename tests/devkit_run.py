"""Running a script in an official tool's own venv: tests/devkit/'s in the nuScenes
devkit's (``.venv-devkit``, NOVA_DEVKIT_PYTHON: it pins numpy < 2), tests/av2/'s in the
av2 package's (``.venv-av2``, NOVA_AV2_PYTHON: it pins its own torch and friends).
``make test`` builds both and sets the variables. Without a variable a test that needs it
is skipped with a reason; with it set to a missing interpreter the test fails.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from tests.paths import DEVKIT_SCRIPTS


def run_venv_script(variable: str, script: Path, *args: object, timeout_s: float = 600) -> str:
    """The stdout of ``script ARGS...`` run by the interpreter the environment variable
    ``variable`` names (an official tool's own venv); the test is skipped when the
    variable is unset and fails, with the script's stderr tail, when it exits non-zero."""
    python = os.environ.get(variable)
    if not python:
        pytest.skip(f"{variable} is not set (make test sets it up)")
    assert Path(python).exists(), f"{variable}={python} does not exist"
    done = subprocess.run(
        [python, str(script), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def run_devkit_script(script: str, *args: object, timeout_s: float = 600) -> str:
    """The stdout of ``tests/devkit/<script> ARGS...`` run by the devkit's interpreter."""
    return run_venv_script(
        "NOVA_DEVKIT_PYTHON", DEVKIT_SCRIPTS / script, *args, timeout_s=timeout_s
    )
