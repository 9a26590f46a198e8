"""nova-data export: every layout loads the way its trainers load it, answers parse back to
the record's action, an interrupted export resumes to the same bytes, text answers score."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.drive.scoring.open_loop import score_text_answers
from nova_data.errors import ConfigError
from nova_data.export.conversation import load_template, parse_answer, stated_action
from nova_data.export.run import ExportConfig, export
from nova_data.reading.dataset import ShardDataset, read_manifest


@pytest.fixture(scope="module")
def shards(nuscenes_root3, small_record_config, tmp_path_factory) -> Path:
    """Two scenes in train and one in val."""
    from nova_data.build import BuildConfig, build_shards
    from nova_data.sources.nuscenes.source import NuScenesSource

    names = NuScenesSource(nuscenes_root3, "v1.0-mini").scene_names()
    tmp = tmp_path_factory.mktemp("export")
    split_file = tmp / "splits.json"
    split_file.write_text(json.dumps({"train": names[:2], "val": names[2:]}))
    out = tmp / "ds"
    result = build_shards(
        BuildConfig(
            out=out,
            source="nuscenes",
            root=nuscenes_root3,
            record=small_record_config,
            split_file=split_file,
            row_group_size=4,
        )
    )
    assert not result.errors and not result.failed
    return out


def _export(shards, out, to, **kw) -> Path:
    export(ExportConfig(shards=shards, out=out, to=to, **kw))
    return out


def _records(shards, split):
    return list(ShardDataset(shards, split=split, transform=None))


def test_hf_folder_loads_with_datasets_with_splits_and_decoded_images(shards, tmp_path):
    datasets = pytest.importorskip("datasets")
    out = _export(shards, tmp_path / "hf", "hf", views=("camera", "map", "depth"), part_records=5)
    loaded = datasets.load_dataset(str(out))
    assert set(loaded) == {"train", "validation"}
    dims = dict(read_manifest(shards).dims)
    for split, ours in (("train", "train"), ("validation", "val")):
        want = _records(shards, ours)
        assert len(loaded[split]) == len(want)
        row = loaded[split][0]
        sizes = [im.size for im in row["images"]]
        camera = (dims["image_width"], dims["image_height"])
        assert sizes == [camera, (dims["map_size"], dims["map_size"]), camera]
        assert row["id"] == want[0]["record_id"]
        roles = [m["role"] for m in row["messages"]]
        assert roles == ["system", "user", "assistant"]
        content = row["messages"][1]["content"]
        images = [k for k, c in enumerate(content) if c["type"] == "image"]
        assert [content[k]["index"] for k in images] == [0, 1, 2]
        # Each image where the text names it, and no literal token left for a processor
        # to count as a second image.
        assert not any("<image>" in (c["text"] or "") for c in content)
        assert all(content[k + 1]["text"].startswith(" is ") for k in images)
    card = (out / "README.md").read_text()
    assert card.startswith("---\nlicense: other\nconfigs:") and "path: data/validation-*" in card
    manifest = read_manifest(shards)
    assert manifest.config_hash in card and "terms of use" in card


def test_llava_and_sharegpt_load_as_their_trainers_read_them(shards, tmp_path):
    llava = _export(shards, tmp_path / "llava", "llava", views=("camera", "map"))
    n_train = len(_records(shards, "train"))
    entries = json.loads((llava / "train.json").read_text())
    assert len(entries) == n_train
    for e in entries:
        assert set(e) == {"id", "image", "conversations"}
        assert [t["from"] for t in e["conversations"]] == ["human", "gpt"]
        assert e["conversations"][0]["value"].count("<image>") == len(e["image"]) == 2
        assert all((llava / p).is_file() for p in e["image"])
    # LLaMA-Factory reads the llava files through the registry the export ships.
    info = json.loads((llava / "dataset_info.json").read_text())
    assert info["nova_data_train"] == {
        "file_name": "train.json",
        "formatting": "sharegpt",
        "columns": {"messages": "conversations", "images": "image"},
        "tags": {
            "role_tag": "from",
            "content_tag": "value",
            "user_tag": "human",
            "assistant_tag": "gpt",
        },
    }
    share = _export(shards, tmp_path / "sharegpt", "sharegpt")
    info = json.loads((share / "dataset_info.json").read_text())
    assert info["nova_data_train"]["file_name"] == "train.json"
    assert info["nova_data_val"]["formatting"] == "sharegpt"
    for split in ("train", "val"):
        data = json.loads((share / info[f"nova_data_{split}"]["file_name"]).read_text())
        assert len(data) == len(_records(shards, split))
        for e in data:
            roles = [m["role"] for m in e["messages"]]
            assert roles == ["system", "user", "assistant"]
            # LLaMA-Factory's check: as many <image> tokens as images, images under media_dir.
            text = "".join(m["content"] for m in e["messages"])
            assert text.count("<image>") == len(e["images"]) == 1
            assert all((share / p).is_file() for p in e["images"])
    # The camera image is copied, not re-encoded.
    rec = _records(shards, "train")[0]
    first = json.loads((llava / "train.json").read_text())[0]
    assert (llava / first["image"][0]).read_bytes() == rec["camera_jpeg"]


def test_every_answer_parses_back_to_the_records_action(shards, tmp_path):
    out = _export(shards, tmp_path / "rt", "sharegpt", waypoints=True)
    template = load_template()
    steps = {"steer_rad": 0.5e-4, "speed_mps": 0.5e-2}
    for split in ("train", "val"):
        entries = json.loads((out / f"{split}.json").read_text())
        for e, rec in zip(entries, _records(shards, split), strict=True):
            assert e["id"] == rec["record_id"]
            parsed = parse_answer(template, e["messages"][2]["content"])
            assert parsed is not None
            assert (parsed.steer_rad, parsed.speed_mps) == stated_action(template, rec)
            assert abs(parsed.steer_rad - rec["steer_rad"]) <= steps["steer_rad"] + 1e-9
            assert abs(parsed.speed_mps - rec["speed_mps"]) <= steps["speed_mps"] + 1e-9
            valid = np.asarray(rec["future_valid"], bool)
            n = len(valid) if valid.all() else int(np.argmin(valid))
            assert len(parsed.waypoints) == n
            future = np.asarray(rec["future_xyyaw"]).reshape(-1, 3)[:n, :2]
            if n:
                assert np.allclose(np.array(parsed.waypoints), future, atol=0.005 + 1e-9)


def test_an_export_killed_and_rerun_is_byte_identical(shards, tmp_path):
    whole = _export(shards, tmp_path / "whole", "llava", part_records=2)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "nova_data_cli.main", "export", str(shards), "--to", "llava"]
    cmd += ["--out", str(out), "--part-records", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((out / ".export").glob("*.done.json"))) >= 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    markers = list((out / ".export").glob("*.done.json"))
    assert markers and not (out / "train.json").exists(), "killed before any part, or after the end"
    result = export(ExportConfig(shards=shards, out=out, to="llava", part_records=2))
    assert result.parts_reused >= 2 and result.parts_done >= 1

    def files(root):
        return {
            p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*"))
            if p.is_file() and ".tmp-" not in p.name
        }

    assert files(out) == files(whole)


def test_a_rerun_with_other_settings_is_refused_and_the_same_settings_reuse(shards, tmp_path):
    out = _export(shards, tmp_path / "x", "llava", limit=3)
    again = export(ExportConfig(shards=shards, out=out, to="llava", limit=3))
    assert again.parts_done == 0 and again.parts_reused == 2
    with pytest.raises(ConfigError, match="other settings"):
        export(ExportConfig(shards=shards, out=out, to="llava", limit=4))
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not an export folder"):
        export(ExportConfig(shards=shards, out=tmp_path / "busy", to="hf"))


def test_a_workers_export_equals_a_single_process_one(shards, tmp_path):
    one = _export(shards, tmp_path / "one", "hf", part_records=3)
    two = _export(shards, tmp_path / "two", "hf", part_records=3, workers=2)
    for p in sorted(one.rglob("*")):
        if p.is_file():
            assert (two / p.relative_to(one)).read_bytes() == p.read_bytes(), p.name


def _answers(out: Path) -> list[tuple[str, str]]:
    pairs = []
    for split in ("train", "val"):
        for e in json.loads((out / f"{split}.json").read_text()):
            pairs.append((e["id"], e["conversations"][1]["value"]))
    return pairs


def test_expert_answers_score_zero_action_error_and_bad_answers_are_counted(shards, tmp_path):
    pairs = _answers(_export(shards, tmp_path / "ans", "llava"))
    expert = tmp_path / "expert.jsonl"
    expert.write_text("".join(json.dumps({"id": i, "answer": a}) + "\n" for i, a in pairs))
    result = score_text_answers(shards, expert)
    assert result["all"]["steer_mae_rad"] == 0.0 and result["all"]["speed_mae_mps"] == 0.0
    assert result["answers"]["unparseable"] == 0 and result["answers"]["missing"] == 0
    assert result["all"]["records"] == len(pairs)
    # Exactly 10 % of the answers garbled, some records unanswered, junk lines, unknown ids.
    answered = pairs[: (len(pairs) // 10) * 10]
    lines = []
    for k, (i, a) in enumerate(answered):
        lines.append(json.dumps({"id": i, "answer": "just drive" if k % 10 == 0 else a}))
    lines += ["not json", json.dumps({"id": "nowhere/0", "answer": a}), json.dumps(["x"])]
    mixed = tmp_path / "mixed.jsonl"
    mixed.write_text("\n".join(lines) + "\n")
    res = score_text_answers(shards, mixed)["answers"]
    assert res["unparseable_share"] == 0.1 and res["unparseable"] == len(answered) // 10
    assert res["missing"] == len(pairs) - len(answered)
    assert res["malformed_lines"] == 2 and res["unknown_ids"] == 1


def test_answers_with_waypoints_are_planned_by_them(shards, tmp_path):
    """Expert answers stating the waypoints (export --waypoints): their plan is the logged
    future to the printed 0.01 m, so the planning L2 is at most half a hundredth per axis;
    without waypoints the same answers are planned by their action held."""
    from nova_data.drive.scoring.open_loop import score_planning

    pairs = _answers(_export(shards, tmp_path / "wp", "llava", waypoints=True))
    expert = tmp_path / "wp.jsonl"
    expert.write_text("".join(json.dumps({"id": i, "answer": a}) + "\n" for i, a in pairs))
    plans: dict = {}
    score_text_answers(shards, expert, plans=plans)
    assert len(plans) == len(pairs)
    m = score_planning(shards, {"answers": plans}, references=False)["answers"]["all"]
    for convention in ("stp3", "uniad"):
        assert 0 <= m[convention]["l2_1s_m"] <= 0.005 * 2**0.5 + 1e-6
    held: dict = {}
    plain = tmp_path / "plain.jsonl"
    pairs = _answers(_export(shards, tmp_path / "plain", "llava"))
    plain.write_text("".join(json.dumps({"id": i, "answer": a}) + "\n" for i, a in pairs))
    score_text_answers(shards, plain, plans=held)
    m = score_planning(shards, {"held": held}, references=False)["held"]["all"]
    assert m["uniad"]["l2_1s_m"] > 0.005 * 2**0.5  # an action held is not the path


def test_score_cli_prints_one_table_and_the_answer_counts(shards, tmp_path):
    pairs = _answers(_export(shards, tmp_path / "cli", "llava"))
    preds = tmp_path / "p.jsonl"
    preds.write_text("".join(json.dumps({"id": i, "answer": a}) + "\n" for i, a in pairs))
    out = tmp_path / "score"
    res = CliRunner().invoke(
        cli, ["score", "--data", str(shards), "--predictions", str(preds), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert "0 unparseable" in res.output and "| text answers (p.jsonl) |" in res.output
    assert (out / "open_loop.md").is_file() and (out / "open_loop_answers.json").is_file()
    bad = CliRunner().invoke(cli, ["score", "--predictions", str(preds), "--out", str(out)])
    assert bad.exit_code != 0 and "--data" in bad.output


def test_token_report_counts_with_a_users_tokenizer(shards, tmp_path):
    tokenizers = pytest.importorskip("tokenizers")
    from tokenizers.models import WordLevel
    from tokenizers.pre_tokenizers import Whitespace

    tok = tokenizers.Tokenizer(WordLevel({"[UNK]": 0}, unk_token="[UNK]"))
    tok.pre_tokenizer = Whitespace()
    path = tmp_path / "tokenizer.json"
    tok.save(str(path))
    out = tmp_path / "rep"
    res = CliRunner().invoke(
        cli,
        [
            *("export", str(shards), "--to", "llava", "--out", str(out), "--report"),
            *("--tokenizer", str(path), "--limit", "4"),
        ],
    )
    assert res.exit_code == 0, res.output
    report = json.loads((out / "export.json").read_text())["token_report"]
    entries = [e for s in ("train", "val") for e in json.loads((out / f"{s}.json").read_text())]
    answers = [e["conversations"][1]["value"] for e in entries]
    encoder = tok.compile() if hasattr(tok, "compile") else tok  # tokenizers >= 1.0
    counts = sorted(len(encoder.encode(a, add_special_tokens=False).ids) for a in answers)
    assistant = report["turns"]["assistant"]["tokenizer"]
    assert (assistant["min"], assistant["max"]) == (counts[0], counts[-1])
    assert "not a model tokenizer" in report["counters"]["builtin"]
    assert "| assistant | tokenizer |" in res.output
    # The user turn's images are counted: one per view (the camera alone here).
    assert report["turns"]["user"]["images"] == {"min": 1, "median": 1, "max": 1}
    assert "| user | images | 1 | 1 | 1 |" in res.output


def test_a_template_without_a_key_is_refused_by_name(tmp_path):
    raw = json.loads(json.dumps(load_template().raw))
    del raw["answer_pattern"]
    path = tmp_path / "t.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(ConfigError, match=r"t\.json: missing key\(s\) \['answer_pattern'\]"):
        load_template(path)
    raw = json.loads(json.dumps(load_template().raw))
    raw["answer_pattern"] = "Action: (?P<steer_rad>.*)"
    path.write_text(json.dumps(raw))
    with pytest.raises(ConfigError, match="groups steer_rad and speed_mps"):
        load_template(path)
