"""Table I and Table II-style reports (Markdown + JSON) from closed-loop summaries."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = [
    "paired_delta",
    "table2_markdown",
    "table2_rows",
    "table_markdown",
    "write_figures",
    "write_report",
    "write_table2",
]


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


def paired_delta(a: list[float], b: list[float], n: int = 2000, seed: int = 0) -> dict:
    """mean(a) - mean(b) over the same episodes, with a paired bootstrap 95 % interval.

    Episodes are resampled together for both methods (same start, goal and traffic), so
    the interval reflects the difference rather than each method's own spread; the delta
    is ``significant`` when the interval excludes 0.
    """
    x, y = np.asarray(a, float), np.asarray(b, float)
    if x.shape != y.shape or x.size == 0:
        raise ValueError(f"paired_delta: need the same episodes ({x.size} vs {y.size})")
    idx = np.random.default_rng(seed).integers(0, x.size, (n, x.size))
    deltas = (x[idx] - y[idx]).mean(1)
    lo, hi = float(np.percentile(deltas, 2.5)), float(np.percentile(deltas, 97.5))
    return {"delta": float(x.mean() - y.mean()), "ci": (lo, hi), "significant": lo > 0 or hi < 0}


def table2_rows(rows: list[dict], reference: str = "full") -> list[dict]:
    """Table II rows: each variant's SR and SPL and its delta SR against ``reference``."""
    base = next(r for r in rows if r["ablation"] == reference)
    base_success = [e["success"] for e in base["episodes_detail"]]
    out = []
    for r in rows:
        success = [e["success"] for e in r["episodes_detail"]]
        out.append({**r, "delta_SR": paired_delta(success, base_success)})
    return out


def table2_markdown(rows: list[dict]) -> str:
    """Table II shape: ablation, SR, SPL, delta SR (paired 95 % CI, significance)."""
    lines = [
        "| ablation | episodes | SR (95% CI) | SPL (95% CI) | delta SR (95% CI) | significant |",
        "| --- | ---: | --- | --- | --- | --- |",
    ]
    spl = "{:.2f}".format

    def signed(x: float) -> str:
        return f"{100 * x:+.0f} pt"

    for r in rows:
        d = r["delta_SR"]
        lines.append(
            f"| {r['ablation']} | {r['episodes']} | {_ci(r['SR'], r['SR_ci'], _pct)} | "
            f"{_ci(r['SPL'], r['SPL_ci'], spl)} | {signed(d['delta'])} "
            f"({signed(d['ci'][0])} to {signed(d['ci'][1])}) | "
            f"{'yes' if d['significant'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def write_table2(rows: list[dict], out: Path) -> str:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = table2_rows(rows)
    md = table2_markdown(rows)
    (out / "table2.md").write_text(md)
    (out / "table2.json").write_text(json.dumps(rows, indent=1))
    return md


def write_figures(
    rows: list[dict], out: Path, *, seed: int, plots: bool = True, mcap: bool = False
) -> list[str]:
    """The PNG plots and the optional episode MCAP beside the tables; what was written.

    ``seed``: the town the episodes were driven in (its drivable area is drawn).
    """
    from nova_data.scoring.episode_mcap import write_episode_mcap
    from nova_data.scoring.plots import episode_maps, spl_histogram
    from nova_data.town.config import TownConfig
    from nova_data.town.world import Town

    out = Path(out)
    written = []
    if plots:
        spl_histogram(rows, out / "spl_hist.png")
        drivable = Town.generate(TownConfig(), seed).layout.drivable_area
        episode_maps(drivable, rows, out / "episodes.png")
        written.append(f"plots: {out / 'spl_hist.png'}, {out / 'episodes.png'}")
    if mcap:
        count = write_episode_mcap(rows, out / "episodes.mcap")
        written.append(f"episodes for Foxglove: {out / 'episodes.mcap'} ({count} messages)")
    return written
