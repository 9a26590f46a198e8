"""The nova-data command group."""

from __future__ import annotations

import json
import subprocess
import sys

from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.contract import load_contract
from nova_data.version import __version__


def test_version_and_help():
    runner = CliRunner()
    result = runner.invoke(cli, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output
    result = runner.invoke(cli, ["--help"])
    assert result.exit_code == 0
    assert "--log-level" in result.output


def test_schema_json_is_the_newest_contract():
    result = CliRunner().invoke(cli, ["schema", "--format", "json"])
    assert result.exit_code == 0
    assert json.loads(result.output)["version"] == load_contract().version == 5
    older = CliRunner().invoke(cli, ["schema", "--format", "json", "--version", "1"])
    assert older.exit_code == 0 and json.loads(older.output)["version"] == 1


def test_console_script_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "nova_data_cli.main", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "nova-data" in out.stdout


def test_no_generic_cli_module_installed(tmp_path):
    # Run outside the source tree so only what the install put on sys.path is visible.
    code = (
        "import importlib.util as u; "
        "print(u.find_spec('cli'), u.find_spec('nova_data_cli') is not None)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["None", "True"]


def test_synth_writes_a_dataset_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "town"
    args = [
        "synth",
        "--out",
        str(out),
        "--scenes",
        "1",
        "--duration",
        "2",
        "--image-size",
        "320x180",
        "--workers",
        "1",
        "--vehicles",
        "2",
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert (out / "v1.0-mini" / "scene.json").is_file()
    assert "wrote 1 nuscenes scene(s)" in result.output
    again = CliRunner().invoke(cli, args)
    assert again.exit_code != 0 and str(out) in again.output


def test_synth_rejects_a_bad_image_size(tmp_path):
    result = CliRunner().invoke(cli, ["synth", "--out", str(tmp_path / "x"), "--image-size", "big"])
    assert result.exit_code != 0 and "WIDTHxHEIGHT" in result.output


def test_hold_only_scores_a_light_head_run_with_the_hold_alone(tmp_path):
    """--light-hold --hold-only: a run with a light head gets only its hold row (its plain
    row would repeat its driving weights' run); a run without one keeps its plain row."""
    import json

    from nova_data_cli.score_cmd import _model_variants

    runs = []
    for name, head in (("tiny320", False), ("reader320", True)):
        (run := tmp_path / name).mkdir()
        (run / "config.json").write_text(json.dumps({"model": {"light_head": head}}))
        runs.append(run)
    rows = [(name, hold) for _, name, _, hold in _model_variants(runs, False, True, True)]
    assert rows == [("model (tiny320)", False), ("model (reader320) + red-light hold", True)]
    rows = [(name, hold) for _, name, _, hold in _model_variants(runs, False, True)]
    assert rows == [
        ("model (tiny320)", False),
        ("model (reader320)", False),
        ("model (reader320) + red-light hold", True),
    ]
    assert [hold for *_, hold in _model_variants(runs[1:], False, True, True)] == [True]
    result = CliRunner().invoke(cli, ["score", "--hold-only", "--episodes", "1"])
    assert result.exit_code == 2 and "--hold-only needs --light-hold" in result.output


def test_every_command_is_listed_and_loads_by_name():
    """The group imports a command's module only when it is asked for; every name in
    COMMANDS resolves to a command of that name, and --help lists them all."""
    from nova_data_cli.main import COMMANDS

    for name in COMMANDS:
        assert cli.get_command(None, name).name == name
    result = CliRunner().invoke(cli, ["--help"])
    assert result.exit_code == 0
    assert all(name in result.output for name in COMMANDS)
    assert CliRunner().invoke(cli, ["no-such-command"]).exit_code == 2


def test_build_shards_does_not_import_training_or_scoring():
    import subprocess
    import sys

    code = (
        "import sys; from nova_data_cli.main import cli; "
        "cli.get_command(None, 'build-shards'); "
        "print(sorted(m for m in sys.modules if m.startswith(('nova_data.drive', 'torch'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
