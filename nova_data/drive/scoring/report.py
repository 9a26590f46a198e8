"""Table I and Table II-style reports (Markdown + JSON) from closed-loop summaries."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from nova_data.drive.scoring.json_out import write_scores

__all__ = [
    "compare_sr",
    "paired_delta",
    "sign_test",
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


def _signed_pt(x: float) -> str:
    return f"{100 * x:+.0f} pt"


def _successes(row: dict) -> list[bool]:
    return [e["success"] for e in row["episodes_detail"]]


def compare_sr(rows: list[dict], methods: list[str], against: str) -> list[dict]:
    """Paired delta SR of each row named in ``methods`` against the row ``against``, over
    the same episodes: [{"method", "against", "delta", "ci", "p_value", "significant"}]
    (:func:`paired_delta`), empty when ``against`` was not scored (``--no-baselines``)."""
    by_name = {r["method"]: r for r in rows}
    if against not in by_name:
        return []
    base = _successes(by_name[against])
    return [
        {"method": m, "against": against, **paired_delta(_successes(by_name[m]), base)}
        for m in methods
        if m in by_name
    ]


def _events(episode: dict) -> str:
    """When and where a failed episode's events happened, and when it ended."""
    events = list(episode.get("events", ()))  # table1.json files written before events
    return "; ".join([*events, f"ended at {episode['time_s']:.2f} s"])


def table_markdown(rows: list[dict], comparisons: list[dict] = ()) -> str:
    """Table I shape: method, SR, SPL, collision rate, each with its bootstrap 95 % CI;
    then each comparison of :func:`compare_sr` as a line."""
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
        f"{r['method']} episode {e['episode']}: {e['reason']} ({_events(e)})"
        for r in rows
        for e in r["episodes_detail"]
        if not e["success"]
    ]
    lines += ["", "Failures: " + ("; ".join(failures) if failures else "none")]
    for c in comparisons:
        lo, hi = c["ci"]
        lines += [
            "",
            f"{c['method']} against {c['against']}, paired over the same episodes: delta SR "
            f"{_signed_pt(c['delta'])} (95% CI {_signed_pt(lo)} to {_signed_pt(hi)}; sign test "
            f"p = {c['p_value']:.2f}): "
            + ("significant" if c["significant"] else "not significant at 5 %"),
        ]
    return "\n".join(lines) + "\n"


def write_report(rows: list[dict], out: Path, comparisons: list[dict] = ()) -> str:
    """table1.md and table1.json (the rows; a compared row also carries its comparison as
    ``paired_SR``: against, delta, ci, p_value, significant) in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = table_markdown(rows, comparisons)
    paired = {c["method"]: {k: v for k, v in c.items() if k != "method"} for c in comparisons}
    rows = [{**r, "paired_SR": paired[r["method"]]} if r["method"] in paired else r for r in rows]
    (out / "table1.md").write_text(md)
    write_scores(out / "table1.json", rows)
    return md


def paired_delta(a: list[float], b: list[float], n: int = 2000, seed: int = 0) -> dict:
    """mean(a) - mean(b) over the same episodes, with a paired bootstrap 95 % interval and
    an exact two-sided sign test.

    Episodes are resampled together for both methods (same start, goal and traffic), so
    the interval reflects the difference rather than each method's own spread. The delta
    is ``significant`` when the interval excludes 0 and the sign test over the episodes
    where the two differ (McNemar's exact test for successes) gives ``p_value`` < 0.05:
    a percentile bootstrap of a few episodes is too sure of itself (of 10 episodes, 4 won
    and none lost give the interval [0.1, 0.7] but p = 0.125; one episode won gives [1, 1]).
    """
    x, y = np.asarray(a, float), np.asarray(b, float)
    if x.shape != y.shape or x.size == 0:
        raise ValueError(f"paired_delta: need the same episodes ({x.size} vs {y.size})")
    idx = np.random.default_rng(seed).integers(0, x.size, (n, x.size))
    deltas = (x[idx] - y[idx]).mean(1)
    lo, hi = float(np.percentile(deltas, 2.5)), float(np.percentile(deltas, 97.5))
    p = sign_test(int((x > y).sum()), int((x < y).sum()))
    return {
        "delta": float(x.mean() - y.mean()),
        "ci": (lo, hi),
        "p_value": p,
        "significant": (lo > 0 or hi < 0) and p < 0.05,
    }


def sign_test(wins: int, losses: int) -> float:
    """Exact two-sided p-value of ``wins`` against ``losses`` under a fair coin (ties are
    left out before calling); 1.0 with no untied pair."""
    m, k = wins + losses, min(wins, losses)
    tail = sum(math.comb(m, i) for i in range(k + 1)) / 2.0**m
    return min(1.0, 2.0 * tail)


def table2_rows(rows: list[dict], reference: str = "full") -> list[dict]:
    """Table II rows: each variant's SR and SPL and its delta SR against ``reference``."""
    base = next(r for r in rows if r["ablation"] == reference)
    base_success = _successes(base)
    return [{**r, "delta_SR": paired_delta(_successes(r), base_success)} for r in rows]


def table2_markdown(rows: list[dict]) -> str:
    """Table II shape: ablation, SR, SPL, delta SR (paired 95 % CI, significance)."""
    lines = [
        "| ablation | episodes | SR (95% CI) | SPL (95% CI) | delta SR (95% CI) | significant |",
        "| --- | ---: | --- | --- | --- | --- |",
    ]
    spl = "{:.2f}".format
    for r in rows:
        d = r["delta_SR"]
        lines.append(
            f"| {r['ablation']} | {r['episodes']} | {_ci(r['SR'], r['SR_ci'], _pct)} | "
            f"{_ci(r['SPL'], r['SPL_ci'], spl)} | {_signed_pt(d['delta'])} "
            f"({_signed_pt(d['ci'][0])} to {_signed_pt(d['ci'][1])}) | "
            f"{'yes' if d['significant'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def write_table2(rows: list[dict], out: Path) -> str:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = table2_rows(rows)
    md = table2_markdown(rows)
    (out / "table2.md").write_text(md)
    write_scores(out / "table2.json", rows)
    return md


def write_figures(
    rows: list[dict], out: Path, *, seed: int, plots: bool = True, mcap: bool = False
) -> list[str]:
    """The PNG plots and the optional episode MCAP beside the tables; what was written.

    ``seed``: the town the episodes were driven in (its drivable area is drawn).
    """
    from nova_data.drive.scoring.episode_mcap import write_episode_mcap
    from nova_data.drive.scoring.plots import episode_maps, spl_histogram
    from nova_data.town.config import TownConfig
    from nova_data.town.world.town import Town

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
