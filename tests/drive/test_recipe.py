"""Training recipes: the packed models' recipes are their runs' settings, the CLI reads a
recipe and lets its own options override it, and a bad recipe names section and key."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.drive.model.recipe import load_recipe, recipe_of
from nova_data.drive.model.train import TrainConfig
from nova_data.errors import ConfigError
from tests.paths import REPO

ROOT = REPO


@pytest.mark.parametrize("name", ["tiny320", "reader320"])
def test_the_packed_models_recipes_are_their_runs_settings(name, monkeypatch, tmp_path):
    monkeypatch.chdir(ROOT)  # recipe paths are from the working folder
    train = json.loads((ROOT / "models" / name / "config.json").read_text())["train"]
    if name == "tiny320":  # its init, the base run, is not shipped
        train["init"] = None
    text = (ROOT / "recipes" / f"{name}.toml").read_text()
    if name == "tiny320":
        text = text.replace('init = "runs/tiny160/checkpoint.pt"\n', "")
    (path := tmp_path / f"{name}.toml").write_text(text)
    settings = load_recipe(path)
    cfg = TrainConfig.of(data="d", out=Path("o"), **settings)
    want = {k: v for k, v in train.items() if k not in ("data", "out")}
    got = json.loads(json.dumps(cfg.flat(), default=str))
    assert {k: got[k] for k in want} == want


def test_every_recipe_in_the_repo_loads(monkeypatch, tmp_path):
    monkeypatch.chdir(ROOT)
    paths = sorted((ROOT / "recipes").glob("*.toml"))
    assert {p.stem for p in paths} >= {"tiny80", "tiny160", "tiny320", "reader320"}
    for path in paths:  # tiny320's init is the base run's checkpoint, made by tiny160's
        text = path.read_text().replace('init = "runs/tiny160/checkpoint.pt"\n', "")
        (check := tmp_path / path.name).write_text(text)
        TrainConfig.of(data="d", out=Path("o"), **load_recipe(check))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "[optim]\nsteps = 3\n",
            r"optim.steps is not a setting of \[optim\] \(it belongs in \[run\]\)",
        ),
        ("[data]\nbatch_size = 3\n", r"unknown section \[data\].*given on the command line"),
        ("[optim]\nlr = true\n", "optim.lr: True is not a number"),
        ("[run]\nsteps = 2.5\n", "run.steps: 2.5 is not an integer"),
        ("[init]\ninit = 'nowhere.pt'\n", "init.init: nowhere.pt is not a file"),
        ("[run\n", "not a readable TOML recipe"),
    ],
)
def test_a_bad_recipe_names_section_and_key(text, message, tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_recipe(path)


def test_recipe_of_writes_what_load_recipe_reads(tmp_path):
    settings = {"steps": 7, "lr": 0.001, "lr_schedule": "cosine", "ego_history": True}
    path = tmp_path / "r.toml"
    path.write_text(recipe_of(settings))
    assert load_recipe(path) == settings


def test_the_cli_reads_a_recipe_and_its_options_override_it(built_dataset, tmp_path):
    recipe = tmp_path / "r.toml"
    recipe.write_text(
        "[run]\nsteps = 2\nval_every = 1\n[optim]\nbatch_size = 4\nlr = 0.001\n"
        '[loss]\nspeed_loss = "sqrt"\n'
    )
    run = tmp_path / "run"
    args = ["train", "--data", str(built_dataset), "--out", str(run), "--recipe", str(recipe)]
    result = CliRunner().invoke(cli, [*args, "--lr", "0.003"])
    assert result.exit_code == 0, result.output
    train = json.loads((run / "config.json").read_text())["train"]
    assert (train["steps"], train["val_every"], train["batch_size"]) == (2, 1, 4)
    assert train["speed_loss"] == "sqrt" and train["lr"] == 0.003  # the flag wins
    assert train["lr_schedule"] == "constant"  # neither says: the default
    bad = tmp_path / "bad.toml"
    bad.write_text("[optim]\nsteps = 3\n")
    result = CliRunner().invoke(cli, [*args[:-1], str(bad), "--out", str(tmp_path / "r2")])
    assert result.exit_code != 0 and "optim.steps is not a setting of [optim]" in result.output


def test_every_train_option_is_a_setting_declared_once():
    """The command's options are the settings' declarations (train_config.py): the same
    names, defaults and help, nothing written a second time in the CLI."""
    from nova_data.drive.model.train_config import setting_fields

    params = {p.name: p for p in cli.get_command(None, "train").params}
    fields = setting_fields()
    assert set(params) - set(fields) == {"data", "out", "recipe", "resume", "log_every"}
    for name, (_, field, _) in fields.items():
        assert params[name].default == field.default, name
        assert params[name].help == field.metadata["help"], name


def test_a_config_groups_its_settings_and_reads_flat_again():
    cfg = TrainConfig.of("d", "o", lr=1e-3, steps=5, light_loss=0.5, light_from="camera")
    assert (cfg.optim.lr, cfg.run.steps, cfg.loss.light_loss) == (1e-3, 5, 0.5)
    assert cfg.model.light_from == "camera" and cfg.run.epochs is None
    flat = cfg.flat()
    again = TrainConfig.of(flat.pop("data"), flat.pop("out"), **flat)
    assert again == cfg
    assert TrainConfig.of("d", "o").run.epochs == 10  # neither epochs nor steps: 10 epochs


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"batch_size": 0}, r"optim.batch_size: 0 is outside \[1, inf\]"),
        ({"balance_steer": 1.5}, r"loss.balance_steer: 1.5 is outside \[0.0, 1.0\]"),
        ({"preset": "huge"}, r"run.preset: 'huge' is not one of"),
        ({"steps": 2.5}, "run.steps: 2.5 is not an integer"),
        ({"lr": float("nan")}, "optim.lr: nan is not a finite number"),
        ({"warmup": 3}, "warmup: not a training setting"),
        ({"train_added_only": True}, "train_added_only: needs init"),
    ],
)
def test_a_bad_setting_names_its_section_and_key(settings, message):
    with pytest.raises(ConfigError, match=message):
        TrainConfig.of("d", "o", **settings)
