"""Where the tests find the repository's own files, wherever in tests/ they sit."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEVKIT_SCRIPTS = REPO / "tests" / "devkit"
