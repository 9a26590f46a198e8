"""WOD-E2E challenge submissions: the protos read back through the wire decoder, the
metadata checked, the frame list honoured, and the CLI end to end on a town export."""

from __future__ import annotations

import tarfile

import numpy as np
import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.build import BuildConfig, build_shards
from nova_data.drive.scoring.wod_e2e_submission import (
    SubmissionMeta,
    decode_submission,
    encode_submission,
    frame_predictions,
    read_frame_list,
    write_submission,
)
from nova_data.errors import ConfigError, ShardError
from nova_data.town.config import TownConfig
from nova_data.town.export.wod_e2e_export import export_wod_e2e

META = {
    "account_name": "someone@example.com",
    "unique_method_name": "tiny plan",
    "uses_public_model_pretraining": False,
    "num_model_parameters": "1.2M",
    "authors": ["A. Person", "B. Person"],
    "public_model_names": [],
}


def test_a_submission_reads_back_with_every_field():
    meta = SubmissionMeta.from_mapping(META, "meta.toml")
    xy = np.stack([np.arange(1, 21) * 0.5, np.linspace(0, 1, 20)], 1)
    back = decode_submission(encode_submission(meta, [("ab-3", xy), ("ab-4", 2 * xy)]))
    assert back["submission_type"] == 1
    assert [n for n, _ in back["predictions"]] == ["ab-3", "ab-4"]
    assert np.allclose(back["predictions"][1][1], 2 * xy, atol=1e-6)
    assert back["meta"]["authors"] == ["A. Person", "B. Person"]
    assert back["meta"]["num_model_parameters"] == "1.2M"
    assert back["meta"]["uses_public_model_pretraining"] is False


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"num_model_parameters": "lots"}, "not a count"),
        ({"uses_public_model_pretraining": "no"}, "must be true or false"),
        ({"account": "x"}, "unknown key"),
        ({"unique_method_name": " "}, "non-empty string"),
    ],
)
def test_bad_metadata_names_the_key(change, message):
    raw = {**META, **change}
    with pytest.raises(ConfigError, match=message):
        SubmissionMeta.from_mapping(raw, "meta.toml")
    raw = {k: v for k, v in META.items() if k != "num_model_parameters"}
    with pytest.raises(ConfigError, match=r"missing required key.*num_model_parameters"):
        SubmissionMeta.from_mapping(raw, "meta.toml")


def test_frames_are_chosen_by_the_frame_list_and_every_one_needs_a_plan(tmp_path):
    rows = [
        {"record_id": f"r{i}", "split": "test", "source_frame_name": f"s-{i}"} for i in range(3)
    ]
    plans = {f"r{i}": np.zeros((8, 3)) + i for i in range(3)}
    got = frame_predictions(rows, plans, 0.5, frames=["s-2", "s-0"])
    assert [n for n, _ in got] == ["s-2", "s-0"] and got[0][1].shape == (20, 2)
    with pytest.raises(ShardError, match=r"1 frame.* not in the shards: s-9"):
        frame_predictions(rows, plans, 0.5, frames=["s-9"])
    with pytest.raises(ShardError, match="no plan of 3 s or more: s-1"):
        frame_predictions(rows, {**plans, "r1": np.zeros((4, 3))}, 0.5)
    (tmp_path / "list.json").write_text('{"s": [0, 2]}')
    assert read_frame_list(tmp_path / "list.json") == ["s-0", "s-2"]
    with pytest.raises(ShardError, match="predicted twice"):
        write_submission(tmp_path / "o", SubmissionMeta.from_mapping(META, "m"), got + got[:1])


def test_export_cli_writes_a_checked_archive(tmp_path):
    root = tmp_path / "test"
    export_wod_e2e(
        root, TownConfig(scene_duration_s=1.5), 2, 1, split="testing", shards=1, image_scale=0.1
    )
    shards = tmp_path / "shards"
    build_shards(BuildConfig(out=shards, source="waymo-e2e", root=root, index_cache=tmp_path / "c"))
    meta = tmp_path / "meta.toml"
    meta.write_text(
        'account_name = "a@b.c"\nunique_method_name = "cv"\n'
        'uses_public_model_pretraining = false\nnum_model_parameters = "0"\n'
    )
    out = tmp_path / "sub"
    args = ["export", str(shards), "--to", "wod-e2e-submission", "--out", str(out)]
    result = CliRunner().invoke(cli, [*args, "--submission-meta", str(meta)])
    assert result.exit_code != 0 and "exactly one of --checkpoint" in result.output
    args += ["--plan-baseline", "constant-velocity", "--submission-meta", str(meta)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    with tarfile.open(out / "cv.tar.gz") as tar:
        names = tar.getnames()
        data = tar.extractfile(names[0]).read()
    assert names == ["cv.binproto-00000-of-00001"]
    back = decode_submission(data)
    assert len(back["predictions"]) == 15 and all(
        xy.shape == (20, 2) for _, xy in back["predictions"]
    )
    assert all(n.count("-") == 1 for n, _ in back["predictions"])
    # Constant velocity: straight ahead, evenly spaced.
    xy = back["predictions"][0][1]
    assert np.allclose(xy[:, 1], 0) and np.allclose(np.diff(xy[:, 0]), xy[0, 0], atol=1e-5)
    result = CliRunner().invoke(
        cli,
        [
            "export",
            str(shards),
            "--to",
            "llava",
            "--out",
            str(tmp_path / "l"),
            "--frames",
            str(meta),
        ],
    )
    assert result.exit_code != 0 and "only for --to wod-e2e-submission" in result.output


def test_the_wire_bytes_are_the_protos_field_by_field():
    """The bytes written out by hand from end_to_end_driving_submission.proto's field
    numbers (keys as hex), independent of the project's encoder."""
    xs, ys = np.arange(1, 21, dtype="<f4"), np.zeros(20, "<f4")
    traj = bytes.fromhex("0a50") + xs.tobytes() + bytes.fromhex("1250") + ys.tobytes()
    inner = bytes.fromhex("0a03") + b"a-1" + bytes.fromhex("12a401") + traj  # 164-byte traj
    expected = (
        bytes.fromhex("0aac01")
        + inner  # predictions (1), 172 bytes
        + bytes.fromhex("1001")  # submission_type (2) = E2ED_SUBMISSION
        + bytes.fromhex("1a01")
        + b"a"  # account_name (3)
        + bytes.fromhex("2201")
        + b"m"  # unique_method_name (4)
        + bytes.fromhex("5800")  # uses_public_model_pretraining (11) = false
        + bytes.fromhex("6201")
        + b"0"  # num_model_parameters (12)
    )
    meta = SubmissionMeta.from_mapping(
        {
            "account_name": "a",
            "unique_method_name": "m",
            "uses_public_model_pretraining": False,
            "num_model_parameters": "0",
        },
        "meta",
    )
    assert encode_submission(meta, [("a-1", np.stack([xs, ys], 1))]) == expected
