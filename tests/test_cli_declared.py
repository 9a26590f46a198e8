"""Command-line options made from declared settings (cli/declared.py, config/settings.py)."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from nova_data_cli.declared import config_values, declared_options
from nova_data_cli.main import cli

from nova_data.build import BuildConfig, scene_list
from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, section, setting
from nova_data.engine import EngineConfig
from nova_data.errors import ConfigError
from nova_data.sources.registry import source_names, source_spec


def _probe(command: click.Command, args: list[str]) -> BuildConfig:
    """The BuildConfig build-shards makes of ``args`` (the build itself not run)."""
    seen = []

    def capture(cfg):
        seen.append(cfg)
        raise SystemExit(0)

    import nova_data_cli.build_cmd as build_cmd

    original = build_cmd._build_with_progress
    build_cmd._build_with_progress = capture
    try:
        result = CliRunner().invoke(command, args)
    finally:
        build_cmd._build_with_progress = original
    assert result.exit_code == 0, result.output
    return seen[0]


@pytest.mark.parametrize("source", source_names())
def test_every_build_shards_option_is_a_declared_setting_and_back(source):
    """build-shards offers exactly the fields of BuildConfig and EngineConfig that declare
    a command-line form, and those of the source it reads, each with the declaration's
    help text."""
    command = cli.get_command(None, "build-shards")
    root = ["--root", "/"] if source_spec(source).needs_root else []
    command.parse_args(click.Context(command), ["--source", source, "--out", "o", *root])
    options = {p.name: p for p in command.params if p.name != "help"}
    declared = {}
    classes = (
        (BuildConfig, {"engine"}),
        (EngineConfig, set()),
        (source_spec(source).options, set()),
    )
    for cls, skip in classes:
        for f in dataclasses.fields(cls):
            form = f.metadata.get("cli")
            if f.name in skip or form is None:
                continue
            dest = form.flag.split("/")[0][2:].replace("-", "_") if form.flag else f.name
            declared[dest] = f
    assert set(options) == set(declared)
    for dest, f in declared.items():
        assert options[dest].help == (f.metadata["help"] or None), dest
    # Not offered: how Parquet row groups and Ray's CPUs per task are sized.
    assert "row_group_size" not in options and "cpus_per_task" not in options


def test_the_command_line_forms_become_the_fields_values(tmp_path):
    command = cli.get_command(None, "build-shards")
    names = tmp_path / "scenes.txt"
    names.write_text("scene-0001\n\nscene-0002\n")
    record = tmp_path / "record.toml"
    record.write_text("[record]\nimage_size = [128, 128]\n[depth]\ngrid = 8\n")
    cfg = _probe(
        command,
        [
            *("--out", str(tmp_path / "o"), "--scenes", str(names), "--config", str(record)),
            *("--town-three-way", "traffic-light", "--town-grid", "4", "5", "--seed", "7"),
            *("--town-duration", "3", "--engine", "local", "--task-memory-mb", "64"),
        ],
    )
    assert cfg.source == "town" and cfg.scenes == ("scene-0001", "scene-0002")
    assert cfg.record.image_size == (128, 128) and cfg.record.depth.grid == 8
    town = cfg.source_options
    assert town.three_way == "traffic_light" and town.grid == (4, 5)
    assert (town.seed, town.duration_s) == (7, 3.0)
    assert cfg.engine == EngineConfig(kind="local", memory_mb=64.0)
    assert cfg.workers == (os.cpu_count() or 1)  # the CLI's own default
    root = ["--root", str(tmp_path), "--scenes", "a,b,,c"]
    listed = _probe(command, ["--out", str(tmp_path / "o"), *root])
    assert listed.source == "nuscenes" and listed.scenes == ("a", "b", "c")


def test_defaults_left_alone_give_the_library_config(tmp_path):
    """Options not given are the fields' defaults, so the command's config hash is the
    library's (only the worker count, which no output depends on, differs)."""
    cfg = _probe(cli.get_command(None, "build-shards"), ["--out", str(tmp_path)])
    library = BuildConfig(out=str(tmp_path), workers=cfg.workers)
    assert cfg == library and cfg.config_hash == library.config_hash


def test_a_bad_record_toml_is_an_error_naming_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[depth]\nnope = 1\n")
    result = CliRunner().invoke(
        cli, ["build-shards", "--out", str(tmp_path / "o"), "--config", str(bad)]
    )
    assert result.exit_code == 3
    assert f"{bad}: depth.nope is not a setting of [depth]" in result.output
    assert not (tmp_path / "o").exists()


def test_bounds_are_checked_in_the_library_and_offered_by_the_option(tmp_path):
    with pytest.raises(ConfigError, match=r"town.grid: 1 is outside \[2, inf\]"):
        BuildConfig(out=tmp_path, source_options={"grid": (3, 1)})
    with pytest.raises(ConfigError, match=r"town.drift_m: 2.5 is outside \[0.0, 2.0\]"):
        BuildConfig(out=tmp_path, source_options={"drift_m": 2.5})
    with pytest.raises(ConfigError, match=r"nuscenes.index_fingerprint: 'nope' is not one of"):
        BuildConfig(out=tmp_path, root=tmp_path, source_options={"index_fingerprint": "nope"})
    with pytest.raises(ConfigError, match="max_speed_mps: 'fast' is not a number"):
        BuildConfig(out=tmp_path, max_speed_mps="fast")
    with pytest.raises(ConfigError, match=r"engine.max_retries: -1 is outside"):
        EngineConfig(max_retries=-1)
    result = CliRunner().invoke(
        cli, ["build-shards", "--out", str(tmp_path), "--town-grid", "1", "3"]
    )
    assert result.exit_code == 2 and "1 is not in the range x>=2" in result.output


def test_scene_list_reads_a_file_or_commas(tmp_path):
    assert scene_list("a,b") == ("a", "b") == scene_list("a, b")
    assert scene_list(",") is None
    listed = tmp_path / "s.txt"
    listed.write_text(" x \ny\n")
    assert scene_list(str(listed)) == ("x", "y")


@dataclass(frozen=True)
class _Inner:
    level: int = setting(1, "A level.", low=0)


@dataclass(frozen=True)
class _Outer:
    path: Path | None = setting(None, "A file.", cli=CliForm(path="file"))
    mode: str = setting(
        "one_way", "A mode.", choices=("one_way", "two_way"), cli=CliForm(hyphens=True)
    )
    hidden: int = setting(3, "Not on the command line.", cli=None)
    inner: _Inner = section(_Inner)

    def __post_init__(self) -> None:
        check_declared(self)


def test_a_made_up_config_round_trips_through_its_options(tmp_path):
    seen = []

    @click.command()
    @declared_options(_Outer)
    def command(**options):
        seen.append(_Outer(**config_values(_Outer, options)))

    given = tmp_path / "f"
    given.write_text("")
    result = CliRunner().invoke(
        command, ["--path", str(given), "--mode", "two-way", "--level", "4"]
    )
    assert result.exit_code == 0, result.output
    assert seen == [_Outer(path=given, mode="two_way", inner=_Inner(level=4))]
    result = CliRunner().invoke(command, ["--help"])
    assert "[one-way|two-way]" in result.output and "--hidden" not in result.output
    missing = CliRunner().invoke(command, ["--path", str(tmp_path / "absent")])
    assert missing.exit_code == 2 and "does not exist" in missing.output


def test_two_settings_may_not_share_an_option():
    @dataclass(frozen=True)
    class Clash:
        seed: int = setting(0, "One.")
        town_seed: int = setting(0, "Two.", cli=CliForm(flag="--seed"))

    with pytest.raises(TypeError, match="share an option name"):
        declared_options(Clash)


def _declared_dests(*classes: type) -> set[str]:
    """The option dests of every command-line setting of ``classes``."""
    out = set()
    for cls in classes:
        for f in dataclasses.fields(cls):
            form = f.metadata.get("cli")
            if form is not None:
                out.add(form.flag.split("/")[0][2:].replace("-", "_") if form.flag else f.name)
    return out


def _configs(command: str) -> tuple[type, ...]:
    from nova_data.drive.scoring.score_config import ScoreConfig
    from nova_data.drive.scoring.submission_config import SubmissionInputs
    from nova_data.export.config import ExportConfig, ExportRequest
    from nova_data.town.config import TownConfig
    from nova_data.town.export.synth import SynthConfig

    return {
        "score": (ScoreConfig,),
        "synth": (SynthConfig, TownConfig),
        "export": (ExportRequest, ExportConfig, SubmissionInputs),
    }[command]


@pytest.mark.parametrize("command", ["score", "synth", "export"])
def test_every_option_of_score_synth_and_export_is_a_declared_setting(command):
    """These commands offer exactly their configs' command-line settings (export also
    its SHARDS argument), with each declaration's help."""
    params = cli.get_command(None, command).params
    offered = {p.name for p in params if isinstance(p, click.Option) and p.name != "help"}
    assert offered == _declared_dests(*_configs(command))
    helps = {
        (f.metadata["cli"].flag or "").split("/")[0][2:].replace("-", "_") or f.name: f
        for cls in _configs(command)
        for f in dataclasses.fields(cls)
        if f.metadata.get("cli")
    }
    for p in params:
        if p.name in helps:
            assert p.help == (helps[p.name].metadata["help"] or None), p.name


def test_a_setting_two_commands_share_is_declared_once():
    """score's episodes, seed, time cap and workers are ablate's; its template is
    export's; export's answers file is score's; the town source's scenes and seed are
    synth's; its scene length, drift, grid and 3-way control are TownConfig's."""
    from nova_data.drive.scoring.ablation_config import AblationConfig
    from nova_data.drive.scoring.score_config import ScoreConfig
    from nova_data.drive.scoring.submission_config import SubmissionInputs
    from nova_data.export.config import ExportConfig
    from nova_data.town.config import TownConfig
    from nova_data.town.export.synth import SynthConfig
    from nova_data.town.source import TownSourceOptions

    def field(cls, name):
        return next(f for f in dataclasses.fields(cls) if f.name == name)

    pairs = [
        (ScoreConfig, "episodes", AblationConfig, "episodes"),
        (ScoreConfig, "seed", AblationConfig, "seed"),
        (ScoreConfig, "max_episode_s", AblationConfig, "max_episode_s"),
        (ScoreConfig, "workers", AblationConfig, "workers"),
        (ScoreConfig, "template", ExportConfig, "template"),
        (SubmissionInputs, "predictions", ScoreConfig, "predictions"),
        (TownSourceOptions, "scenes", SynthConfig, "scenes"),
        (TownSourceOptions, "seed", SynthConfig, "seed"),
        (TownSourceOptions, "duration_s", TownConfig, "scene_duration_s"),
        (TownSourceOptions, "drift_m", TownConfig, "ego_drift_m"),
        (TownSourceOptions, "grid", TownConfig, "grid"),
        (TownSourceOptions, "three_way", TownConfig, "three_way_control"),
    ]
    for cls, name, original, of in pairs:
        a, b = field(cls, name), field(original, of)
        assert a.default == b.default and a.metadata["choices"] == b.metadata["choices"], name
        if a.metadata["low"] != b.metadata["low"]:  # the town's scenes need 2 s at least
            assert (cls, name) == (TownSourceOptions, "duration_s")


def test_synth_offers_the_town_settings_town_config_declares():
    from nova_data.town.config import TownConfig

    command = cli.get_command(None, "synth")
    options = {p.name: p for p in command.params}
    for f in dataclasses.fields(TownConfig):
        form = f.metadata.get("cli")
        if form is None:
            continue
        dest = form.flag[2:].replace("-", "_") if form.flag else f.name
        assert options[dest].help == f.metadata["help"]
        assert options[dest].default == f.default  # the CLI's default is the library's
    with pytest.raises(ConfigError, match=r"camera_hz: 20.0 is outside \[2.0, 12.0\]"):
        TownConfig(camera_hz=20.0)
    with pytest.raises(ConfigError, match="location: 'atlantis' is not one of"):
        TownConfig(location="atlantis")
    result = CliRunner().invoke(cli, ["synth", "--out", "x", "--vehicles", "-1"])
    assert result.exit_code == 2 and "-1 is not in the range x>=0" in result.output


def test_ablate_offers_ablation_config_and_refuses_an_unknown_variant(tmp_path):
    from nova_data.drive.scoring.ablation_config import AblationConfig

    command = cli.get_command(None, "ablate")
    offered = {p.name for p in command.params if p.name != "help"}
    declared = {f.name for f in dataclasses.fields(AblationConfig) if f.metadata.get("cli")}
    assert offered == declared and "town" not in offered  # the scored town is fixed
    result = CliRunner().invoke(
        cli, ["ablate", "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--variants", "x"]
    )
    assert result.exit_code == 3 and "ablate: unknown variant(s) ['x']" in result.output
    options = {p.name: p.default for p in command.params if p.name != "help"}
    options.update(data=tmp_path, out=tmp_path, variants="full, no-map-tokens", steps=3)
    cfg = AblationConfig(**config_values(AblationConfig, options))
    assert cfg.variants == ("full", "no-map-tokens") and cfg.steps == 3


def test_export_offers_export_config_and_score_shares_its_template(tmp_path):
    from nova_data.export.config import ExportConfig

    command = cli.get_command(None, "export")
    offered = {p.name for p in command.params}
    declared = {
        (f.metadata["cli"].flag or "--" + f.name)[2:].replace("-", "_")
        for f in dataclasses.fields(ExportConfig)
        if f.metadata.get("cli")
    }
    assert declared <= offered and {"shards", "to"} <= offered  # SHARDS and --to the command's
    score_template = next(p for p in cli.get_command(None, "score").params if p.name == "template")
    export_template = next(p for p in command.params if p.name == "template")
    assert score_template.help == export_template.help
    args = ["export", str(tmp_path), "--to", "llava", "--out", str(tmp_path / "o")]
    result = CliRunner().invoke(cli, [*args, "--views", "camera,sonar"])
    assert result.exit_code == 3 and "views: 'sonar' is not one of" in result.output
    result = CliRunner().invoke(cli, [*args, "--split", "train,dev"])
    assert result.exit_code == 3 and "splits: 'dev' is not one of" in result.output
    submit = ["export", str(tmp_path), "--to", "wod-e2e-submission", "--out", str(tmp_path / "s")]
    result = CliRunner().invoke(cli, [*submit, "--split", "dev"])
    assert result.exit_code == 3 and "splits: 'dev' is not one of" in result.output
    cfg = ExportConfig(shards=tmp_path, out=tmp_path, to="hf", splits=("val", "train"))
    assert cfg.splits == ("val", "train") and cfg.views == ("camera",)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("jpeg_quality = 90\n", r"unknown section \[jpeg_quality\]"),
        ("[lidar]\nx = 1\n", r"unknown section \[lidar\]; a record config has"),
        ("depth = 3\n[record]\n", r"depth is not a \[section\]"),
        ("[record]\ndepth = 3\n", "record.depth: 3 is not a table of DepthConfig settings"),
        ("[goal]\nmode = 'telepathy'\n", "record.goal.mode: 'telepathy' is not one of"),
        ("[record]\nimage_size = [128, 96]\n[map]\nsize_px = 128\n", None),
    ],
)
def test_a_record_toml_is_read_by_the_shared_section_reader(text, message, tmp_path):
    """build-shards --config and train --recipe share config_toml's reader: every error
    names the file and the section or key."""
    from nova_data.build.record_toml import record_config_from_toml

    path = tmp_path / "r.toml"
    path.write_text(text)
    if message is None:
        cfg = record_config_from_toml(path)
        assert cfg.image_size == (128, 96) and cfg.map.size_px == 128
        return
    with pytest.raises(ConfigError, match=message) as caught:
        record_config_from_toml(path)
    assert str(path) in str(caught.value)


def test_train_help_lists_the_settings_by_recipe_section():
    from nova_data.drive.model.train_config import SECTIONS, setting_fields

    text = CliRunner().invoke(cli, ["train", "--help"], terminal_width=200).output
    headings = [text.index(f"[{name}] settings:") for name in SECTIONS]
    assert headings == sorted(headings) and text.index("--resume") < headings[0]
    for name, (home, _, _) in setting_fields().items():
        at = text.index("--" + name.replace("_", "-") + " ")
        before = [s for s in SECTIONS if text.index(f"[{s}] settings:") < at]
        assert before[-1] == home, name  # under its own section's heading
