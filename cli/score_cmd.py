"""``nova-data score`` (its options are ScoreConfig's declared settings): closed loop in the
synthetic town (Table I) or open loop on shards."""

from __future__ import annotations

import json

import click
from nova_data_cli.declared import config_values, declared_options

from nova_data.drive.scoring.json_out import write_scores
from nova_data.drive.scoring.score_config import ScoreConfig


@click.command("score")
@declared_options(ScoreConfig)
def score_cmd(**options) -> None:
    """Score a model: SR / SPL / collisions in the town, or open-loop errors on shards (of
    a checkpoint and / or of text answers)."""
    cfg = ScoreConfig(**config_values(ScoreConfig, options))
    if cfg.data is not None:
        if cfg.town:
            raise click.UsageError("--town scores closed loop, --data open loop: give one")
        _score_open_loop(cfg)
        return
    if cfg.predictions is not None or cfg.template is not None:
        raise click.UsageError("--predictions / --template score open loop: give --data SHARDS")
    _score_closed_loop(cfg)


def _score_closed_loop(cfg: ScoreConfig) -> None:
    """Table I: the reference controllers and each model variant in the same episodes."""
    from nova_data.drive.env.baselines import ConstantVelocity, Expert, LaneFollower
    from nova_data.drive.scoring.closed_loop import run_episodes, score_run, summarize
    from nova_data.drive.scoring.report import compare_sr, write_figures, write_report

    controllers = [Expert(), ConstantVelocity(), LaneFollower()] if cfg.baselines else []
    for flag, given in (
        ("--safety-override", cfg.safety_override),
        ("--light-hold", cfg.light_hold),
    ):
        if given and not cfg.runs:
            raise click.UsageError(f"{flag} needs --checkpoint")
    if cfg.hold_only and not cfg.light_hold:
        raise click.UsageError("--hold-only needs --light-hold")
    variants = _model_variants(cfg.runs, cfg.safety_override, cfg.light_hold, cfg.hold_only)
    episodes = {
        "seed": cfg.seed,
        "max_episode_s": cfg.max_episode_s,
        "first_episode": cfg.first_episode,
        "workers": cfg.workers,
    }
    rows = []
    with click.progressbar(length=len(controllers) + len(variants), label="scoring") as bar:
        for controller in controllers:
            rows.append(summarize(run_episodes(controller, cfg.episodes, **episodes)))
            bar.update(1)
        for run, name, override, hold in variants:
            rows.append(
                score_run(
                    run,
                    cfg.episodes,
                    name=name,
                    brake_override=override,
                    light_hold=hold,
                    **episodes,
                )
            )
            bar.update(1)
    if not rows:
        raise click.UsageError("nothing to score: give --checkpoint or keep --baselines")
    # Every model row against the goal-ignoring lane follower, paired per episode.
    models = [r["method"] for r in rows[len(controllers) :]]
    click.echo(write_report(rows, cfg.out, compare_sr(rows, models, against=LaneFollower.name)))
    for line in write_figures(rows, cfg.out, seed=cfg.seed, plots=cfg.plots, mcap=cfg.mcap):
        click.echo(line)


def _model_variants(
    runs, safety_override: bool, light_hold: bool, hold_only: bool = False
) -> list[tuple]:
    """The model rows: (run, row name, brake override, red-light hold) for each run, plain
    then with each option asked. With one run the rows keep the driver's own names (and the
    hold needs its light head); with several each is named by its folder and the hold
    applies to those with a light head (with ``hold_only``, instead of their plain row)."""
    if len(runs) == 1:
        return (
            [(runs[0], None, False, False)] * (not (hold_only and light_hold))
            + [(runs[0], None, True, False)] * bool(safety_override)
            + [(runs[0], None, False, True)] * bool(light_hold)
        )
    names = [run.name for run in runs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise click.UsageError(f"--checkpoint: rows are named by folder, and {twice} repeat")
    variants = []
    for run in runs:
        model = json.loads((run / "config.json").read_text())["model"]
        name = f"model ({run.name})"
        held = light_hold and model.get("light_head")
        if not (hold_only and held):
            variants.append((run, name, False, False))
        if safety_override:
            variants.append((run, f"{name} + safety override", True, False))
        if light_hold and model.get("light_head"):
            variants.append((run, f"{name} + red-light hold", False, True))
        elif light_hold:
            click.echo(f"{run}: no light head, scored without the red-light hold", err=True)
    if light_hold and not any(hold for *_, hold in variants):
        raise click.UsageError("--light-hold: none of the checkpoints has a light head")
    return variants


def _score_open_loop(cfg: ScoreConfig) -> None:
    """Open loop: the model's actions (--checkpoint) and / or text answers (--predictions),
    each into its own JSON and one Markdown table of both; then the planning metrics of
    every method and the reference rows in both conventions (open_loop_planning.json),
    NAVSIM's EPDMS / PDMS where the shards hold vectors (open_loop_epdms.json) and WOD-E2E's
    RFS where they hold ratings (open_loop_rfs.json)."""
    runs, data, predictions, template = cfg.runs, cfg.data, cfg.predictions, cfg.template
    out, baselines = cfg.out, cfg.baselines
    from nova_data.drive.scoring.open_loop import (
        score_open_loop,
        score_planning,
        score_rater_feedback,
        score_text_answers,
    )

    if not runs and predictions is None and not baselines:
        raise click.UsageError(
            "open-loop scoring (--data) needs --checkpoint, --predictions or --baselines"
        )
    if template is not None and predictions is None:
        raise click.UsageError("--template is the answers' format: it needs --predictions")
    out.mkdir(parents=True, exist_ok=True)
    rows, plans = {}, {}
    for run in runs:
        from nova_data.drive.model.inference import Policy

        name = f"model ({run.name})"
        plans[name] = {}
        result = score_open_loop(Policy.load(run), data, plans=plans[name])
        suffix = "" if len(runs) == 1 else f"_{run.name}"
        write_scores(out / f"open_loop{suffix}.json", result)
        rows[name] = result["all"]
    if predictions is not None:
        name = f"text answers ({predictions.name})"
        plans[name] = {}
        result = score_text_answers(data, predictions, template, plans=plans[name])
        write_scores(out / "open_loop_answers.json", result)
        rows[name] = result["all"]
        a = result["answers"]
        share = a["unparseable_share"]
        click.echo(
            f"answers: {a['answered']} of {a['records']} records answered, {a['parsed']} parsed, "
            f"{a['unparseable']} unparseable ({share:.1%} of the answered), "
            f"{a['unknown_ids']} unknown ids, {a['malformed_lines']} malformed lines"
            if share is not None
            else f"answers: none of the {a['records']} records is answered"
        )
        for line in a["problems"]:
            click.echo(f"  {line}")
    planning = score_planning(
        data, plans, references=baselines, exclude_logged_collisions=cfg.exclude_logged_collisions
    )
    write_scores(out / "open_loop_planning.json", planning)
    tables = [_open_loop_table(rows)] if rows else []
    tables.append(_planning_tables(planning))
    tables.append(_epdms_section(data, plans, baselines, out))
    rfs = score_rater_feedback(data, plans)
    if rfs is not None:
        write_scores(out / "open_loop_rfs.json", rfs)
        tables.append(_rfs_table(rfs))
    (out / "open_loop.md").write_text("\n\n".join(tables) + "\n")
    click.echo("\n\n".join(tables))


def _planning_tables(results: dict) -> str:
    """Markdown: L2 and collision at 1 / 2 / 3 s of every method, one table a convention."""
    from nova_data.drive.scoring.planning import CONVENTIONS, HORIZONS_S

    tags = [f"{h:g}s" for h in HORIZONS_S]
    out = []
    for convention, meaning in CONVENTIONS.items():
        head = [f"L2 {t} (m)" for t in tags] + ["L2 avg"]
        head += [f"collision {t} (%)" for t in tags] + ["collision avg"]
        lines = [f"Planning, {meaning} ({convention}):", ""]
        lines.append("| method | records | " + " | ".join(head) + " |")
        lines.append("| --- | ---: |" + " ---: |" * len(head))
        for name, result in results.items():
            groups = [(name, result["all"])]
            if len(result["by_split"]) > 1:  # and one row a split
                groups += [(f"{name}, {s}", m) for s, m in result["by_split"].items()]
            for label, m in groups:
                if not m["records"]:
                    lines.append(f"| {label} | 0 |" + " - |" * len(head))
                    continue
                v = m[convention]
                keys = [f"l2_{t}_m" for t in tags] + ["l2_avg_m"]
                cells = ["-" if v[k] is None else f"{v[k]:.3f}" for k in keys]
                keys = [f"collision_{t}_pct" for t in tags] + ["collision_avg_pct"]
                cells += ["-" if v[k] is None else f"{v[k]:.2f}" for k in keys]
                lines.append(f"| {label} | {m['records']} | " + " | ".join(cells) + " |")
        out.append("\n".join(lines))
    first = next(iter(results.values()), None)
    if first is not None:
        ex = first["excluded"]
        out.append(
            f"Excluded from collision: {ex['future_steps_without_a_record']} future steps "
            f"without a record at their time (past an episode's end), "
            f"{ex['agents_gone_from_a_later_record']} agent-steps gone from a later record"
            + (
                f", {ex['records_without_agent_labels']} records whose source labels no road users."
                if ex.get("records_without_agent_labels")
                else "."
            )
        )
        steps = ex["steps_where_the_logged_future_collides"]
        out.append(
            f"The logged future itself collides at {steps} future step(s): "
            + (
                "a method's collision there counts as none (ST-P3 / UniAD; "
                "--count-logged-collisions counts them)."
                if first["logged_collisions_excluded"]
                else "counted for every method (--count-logged-collisions)."
            )
        )
    return "\n\n".join(out)


def _epdms_section(data, plans: dict, baselines: bool, out) -> str:
    """EPDMS of every method into open_loop_epdms.json and its Markdown table, or a line
    saying why there is none."""
    from nova_data.drive.scoring.navsim.shards import score_navsim_shards

    epdms = score_navsim_shards(data, plans, references=baselines)
    if epdms is None:
        return (
            "EPDMS / PDMS: not scored, the shards hold no vector-map columns "
            "(NAVSIM's scores need the lanes: build with --map-vectors)."
        )
    if not epdms:
        return "EPDMS / PDMS: no method to score (give --checkpoint, --predictions or --baselines)."
    write_scores(out / "open_loop_epdms.json", epdms)
    return _epdms_table(epdms)


# EPDMS table columns: (JSON key, header); sub-scores as NAVSIM's CSV names them.
_EPDMS_COLUMNS = (
    ("epdms", "EPDMS"),
    ("pdms", "PDMS (v1)"),
    ("no_at_fault_collisions", "NC"),
    ("drivable_area_compliance", "DAC"),
    ("driving_direction_compliance", "DDC"),
    ("traffic_light_compliance", "TLC"),
    ("ego_progress", "EP"),
    ("time_to_collision_within_bound", "TTC"),
    ("lane_keeping", "LK"),
    ("history_comfort", "HC"),
    ("two_frame_extended_comfort", "EC"),
)


def _epdms_table(results: dict) -> str:
    """Markdown: EPDMS, PDMS and the sub-scores of every method, overall and by split."""
    head = " | ".join(label for _, label in _EPDMS_COLUMNS)
    lines = [
        "NAVSIM scores (one-stage, non-reactive; definitions and where ours differs from "
        "NAVSIM: docs/scoring.md), means over the records scored:",
        "",
        f"| method | records | {head} |",
        "| --- | ---: |" + " ---: |" * len(_EPDMS_COLUMNS),
    ]
    for name, result in results.items():
        groups = [(name, result["all"])]
        if len(result["by_split"]) > 1:
            groups += [(f"{name}, {s}", m) for s, m in result["by_split"].items()]
        for label, m in groups:
            cells = ["-" if m.get(k) is None else f"{m[k]:.3f}" for k, _ in _EPDMS_COLUMNS]
            lines.append(f"| {label} | {m['records']} | " + " | ".join(cells) + " |")
    first = next(iter(results.values()))
    left = ", ".join(f"{n} {why.replace('_', ' ')}" for why, n in first["excluded"].items() if n)
    lines += [
        "",
        "TLC '-': the source records no light state (not available, left out of the product). "
        "EC '-': no plan 0.5 s earlier in the same scene (EC's weight left out). "
        f"Left out: {left or 'none'}; per method in open_loop_epdms.json.",
    ]
    return "\n".join(lines)


def _rfs_table(results: dict) -> str:
    """Markdown: WOD-E2E's Rater Feedback Score and ADE of every method, then per cluster."""

    def cell(value, fmt="{:.3f}") -> str:
        return "-" if value is None else fmt.format(value)

    lines = [
        "Rater Feedback Score (WOD-E2E definition) on the rated frames; ADE against the "
        "top-rated trajectory (the leaderboard's), tutorial ADE against the logged future "
        "over 5 s (Waymo's tutorial self-check):",
        "",
    ]
    lines.append(
        "| method | frames | RFS | RFS cluster mean | inside trust region | "
        "ADE 3 s (m) | ADE 5 s (m) | tutorial ADE (m) |"
    )
    lines.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, m in results.items():
        lines.append(
            f"| {name} | {m['frames']} | {cell(m['rfs'])} | {cell(m['rfs_cluster_mean'])} | "
            f"{cell(m['inside_trust_region_share'], '{:.1%}')} | {cell(m['ade_3s_m'])} | "
            f"{cell(m['ade_5s_m'])} | {cell(m['tutorial_ade_m'])} |"
        )
    clusters = sorted({c for m in results.values() for c in m["rfs_by_cluster"]})
    if clusters:
        lines += ["", "| method | " + " | ".join(clusters) + " |"]
        lines.append("| --- |" + " ---: |" * len(clusters))
        for name, m in results.items():
            by = m["rfs_by_cluster"]
            lines.append(f"| {name} | " + " | ".join(cell(by.get(c)) for c in clusters) + " |")
    first = next(iter(results.values()))
    ex = first["excluded"]
    lines += [
        "",
        f"Excluded: {ex['placeholder_only_frames']} frames with placeholder ratings only "
        f"(score -1); per method, rated frames without a plan and plans shorter than 3 s "
        f"are in open_loop_rfs.json. {first['short_rated_trajectories']} rated trajectories "
        "under 20 points were padded with their last point, as RFS does.",
    ]
    return "\n".join(lines)


def _open_loop_table(rows: dict) -> str:
    keys = [
        ("records", "records", "{:d}"),
        ("steer_mae_rad", "steer MAE (rad)", "{:.4f}"),
        ("speed_mae_mps", "speed MAE (m/s)", "{:.3f}"),
        ("l2_1s_m", "L2 1 s (m)", "{:.3f}"),
        ("l2_2s_m", "L2 2 s (m)", "{:.3f}"),
        ("collision_rate_1s", "collision 1 s", "{:.3f}"),
        ("drivable_compliance_1s", "drivable 1 s", "{:.3f}"),
    ]
    lines = ["| method | " + " | ".join(label for _, label, _ in keys) + " |"]
    lines.append("| --- |" + " ---: |" * len(keys))
    for name, m in rows.items():
        cells = ["-" if m[k] is None else fmt.format(m[k]) for k, _, fmt in keys]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
