"""Where the tests find the repository's own files, wherever in tests/ they sit."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEVKIT_SCRIPTS = REPO / "tests" / "devkit"
AV2_SCRIPTS = REPO / "tests" / "av2"
PY123D_SCRIPTS = REPO / "tests" / "py123d"
TRAINER_SCRIPTS = REPO / "tests" / "trainers"
# Real Argoverse 2 sensor-log files from argoverse/av2-api's own test data (CC BY-NC-SA
# 4.0: tests/fixtures/av2/NOTICE.md).
AV2_FIXTURE = REPO / "tests" / "fixtures" / "av2"
