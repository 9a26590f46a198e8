"""Running one of tests/devkit/'s scripts in the official devkit's own venv.

The devkit pins numpy < 2, so it lives in ``.venv-devkit`` (``make test`` builds it and
points NOVA_DEVKIT_PYTHON at its interpreter). Without that variable a test that needs it
is skipped with a reason; with it set to a missing interpreter the test fails.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from tests.paths import DEVKIT_SCRIPTS


def run_devkit_script(script: str, *args: object, timeout_s: float = 600) -> str:
    """The stdout of ``tests/devkit/<script> ARGS...`` run by the devkit's interpreter
    (the test fails with its stderr's tail when it exits non-zero)."""
    python = os.environ.get("NOVA_DEVKIT_PYTHON")
    if not python:
        pytest.skip("NOVA_DEVKIT_PYTHON is not set (make test sets it up)")
    assert Path(python).exists(), f"NOVA_DEVKIT_PYTHON={python} does not exist"
    done = subprocess.run(
        [python, str(DEVKIT_SCRIPTS / script), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout
