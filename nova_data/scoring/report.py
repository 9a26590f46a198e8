"""Table I-style reports (Markdown + JSON) from closed-loop summaries."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["table_markdown", "write_report"]


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def _ci(value: float, ci, fmt) -> str:
    return f"{fmt(value)} ({fmt(ci[0])}-{fmt(ci[1])})"


def table_markdown(rows: list[dict]) -> str:
    """Table I shape: method, SR, SPL, collision rate, each with its bootstrap 95 % CI."""
    lines = [
        "| method | episodes | SR (95% CI) | SPL (95% CI) | collision (95% CI) |",
        "| --- | ---: | --- | --- | --- |",
    ]
    spl = "{:.2f}".format
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['episodes']} | {_ci(r['SR'], r['SR_ci'], _pct)} | "
            f"{_ci(r['SPL'], r['SPL_ci'], spl)} | {_ci(r['collision'], r['collision_ci'], _pct)} |"
        )
    failures = [
        f"{r['method']} episode {e['episode']}: {e['reason']}"
        for r in rows
        for e in r["episodes_detail"]
        if not e["success"]
    ]
    lines += ["", "Failures: " + ("; ".join(failures) if failures else "none")]
    return "\n".join(lines) + "\n"


def write_report(rows: list[dict], out: Path) -> str:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = table_markdown(rows)
    (out / "table1.md").write_text(md)
    (out / "table1.json").write_text(json.dumps(rows, indent=1))
    return md
