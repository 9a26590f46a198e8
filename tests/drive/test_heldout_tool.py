"""tools/heldout_test.py compare: chunks joined by episode, the report's rule applied."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.paths import REPO

TOOL = REPO / "tools" / "heldout_test.py"


def _chunk(folder: Path, first: int, successes: list[bool]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    details = [{"episode": first + i, "success": s} for i, s in enumerate(successes)]
    last = first + len(successes) - 1
    (folder / f"episodes-{first}-{last}.json").write_text(json.dumps({"episodes_detail": details}))


def _compare(model: Path, base: Path, first: int, episodes: int):
    command = [sys.executable, str(TOOL), "compare", str(model), str(base)]
    command += ["--first", str(first), "--episodes", str(episodes)]
    return subprocess.run(command, capture_output=True, text=True)


def test_compare_joins_chunks_and_says_whether_the_rule_passes(tmp_path):
    model, base = tmp_path / "model", tmp_path / "base"
    # 10 won, 1 lost over 20 episodes in two chunks: p = 0.012, interval above 0.
    _chunk(model, 100, [True] * 10)
    _chunk(model, 110, [True, False] + [True] * 8)
    _chunk(base, 100, [False] * 10 + [True] * 10)
    out = _compare(model, base, 100, 20)
    assert out.returncode == 0, out.stderr
    assert "won 10 [100, 101, 102, 103, 104, 105, 106, 107, 108, 109]" in out.stdout
    assert "lost 1 [111]" in out.stdout
    assert "p = 0.012: passed" in out.stdout
    # The second chunk alone: none won, 1 lost.
    out = _compare(model, base, 110, 10)
    assert out.returncode == 0 and "won 0 []" in out.stdout and "not passed" in out.stdout
    missing = _compare(model, base, 100, 21)
    assert missing.returncode != 0 and "episodes [120] not driven" in missing.stderr
    _chunk(model, 119, [True, True])  # episode 119 twice
    twice = _compare(model, base, 100, 20)
    assert twice.returncode != 0 and "episode 119 is in another chunk too" in twice.stderr
