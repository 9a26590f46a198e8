"""The WOD-E2E source against the town's export with the release's traps, and hostile
files: regrouping shuffled frames, calibrations matched by name and read per frame,
zero timestamps, placeholders, short rated trajectories, differing lengths, the index
cache, the trajectories' alignment, and the records end to end."""

from __future__ import annotations

import json
import logging
import math
import struct

import numpy as np
import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.drive.scoring.open_loop import score_rater_feedback
from nova_data.errors import SourceError
from nova_data.formats.protobuf_wire import Message
from nova_data.formats.tfrecord import iter_records, write_records
from nova_data.reading.dataset import ShardDataset
from nova_data.sources.waymo_e2e.index import discover_shards, index_shards
from nova_data.sources.waymo_e2e.protos import decode_frame, frame_name_prefix
from nova_data.sources.waymo_e2e.source import WaymoE2ESource
from nova_data.town.config import TownConfig
from nova_data.town.export.wod_e2e_export import (
    FOCAL_PX,
    LEAD_S,
    E2ETraps,
    export_wod_e2e,
    sequence_id,
)
from nova_data.town.world.drive import record_drive
from nova_data.town.world.town import Town, World

SCALE = 0.1


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    root = tmp_path_factory.mktemp("e2e") / "val"
    export_wod_e2e(root, TownConfig(scene_duration_s=2.5), 3, 3, shards=3, image_scale=SCALE)
    return root


@pytest.fixture()
def source(export, tmp_path):
    return WaymoE2ESource(export, index_cache=tmp_path / "cache")


def test_shuffled_frames_are_regrouped_by_sequence_in_index_order(export, source):
    names = source.scene_names()
    assert names == sorted(sequence_id(3, i) for i in range(3))
    # The export scatters each sequence over all shards, out of order.
    first = [decode_frame(d, "t").name for _, d in iter_records(discover_shards(export)[0])]
    assert len({n.split("-")[0] for n in first}) > 1
    lengths = set()
    for name in names:
        scene = source.load(name)
        indices = [int(f.token.rsplit("-", 1)[1]) for f in scene.frames]
        assert indices == list(range(indices[0], indices[0] + len(indices)))
        assert indices[0] > 0  # the release's indices need not start at 0
        lengths.add(len(indices))
        assert source.log_of(name) == {"logfile": name, "split": "validation"}
    assert len(lengths) > 1  # sequences of differing length


def test_time_comes_from_the_frame_index_when_timestamps_are_zero(source):
    scene = source.load(source.scene_names()[0])
    t = [f.timestamp_us for f in scene.frames]
    index = [int(f.token.rsplit("-", 1)[1]) for f in scene.frames]
    assert t == [i * 100_000 for i in index]


def test_calibrations_are_matched_by_name_and_read_per_frame(source):
    scene = source.load(source.scene_names()[0])
    # The export lists calibrations in reverse camera order and lets FRONT's focal length
    # change from frame to frame: each frame's FRONT calibration must be its own.
    fx = [f.camera.intrinsics[0, 0] for f in scene.frames]
    gain = [1.0 + 0.002 * (k % 5) for k in range(len(fx))]
    assert np.allclose(fx, [FOCAL_PX * SCALE * g for g in gain])
    assert scene.frames[0].camera.width_px == round(972 * SCALE)
    assert scene.frames[0].camera.height_px == round(1079 * SCALE)
    rear = WaymoE2ESource(source.root, camera="REAR", index_cache=source.root.parent / "c2")
    cam = rear.load(source.scene_names()[0]).frames[0].camera
    assert (cam.width_px, cam.height_px) == (round(972 * SCALE), round(551 * SCALE))
    assert cam.load_jpeg()[:2] == b"\xff\xd8"


def test_the_aligned_path_is_the_drive(source):
    """The frames' poses, rebuilt from their trajectories alone, are the town's poses
    (relative to the first frame) to within centimetres."""
    name = source.scene_names()[0]
    scene = source.load(name)
    town = Town.generate(TownConfig(scene_duration_s=2.5), 3)
    log = record_drive(World(town, scene_seed=0), LEAD_S + 2.5 + 5.2)
    assert sequence_id(3, 0) == name
    x0, y0, yaw0 = log.ego_state(LEAD_S)[:3]
    c, s = math.cos(yaw0), math.sin(yaw0)
    for k, frame in enumerate(scene.frames):
        x, y, yaw = log.ego_state(LEAD_S + 0.1 * k)[:3]
        want = (c * (x - x0) + s * (y - y0), -s * (x - x0) + c * (y - y0))
        got = frame.ego_pose.world_from_ego.translation[:2]
        assert np.hypot(*(got - want)) < 0.05, k
        assert (
            abs(math.remainder(frame.ego_pose.world_from_ego.yaw_rad - (yaw - yaw0), 2 * math.pi))
            < 0.01
        )


def test_ratings_placeholders_and_short_trajectories(source):
    counts = {
        i: sum(f.plan.rated_xy is not None for f in source.load(sequence_id(3, i)).frames)
        for i in range(3)
    }
    # One rated frame per validation sequence, but (as in the release) one sequence has
    # none and one has two.
    assert counts == {0: 1, 1: 0, 2: 2}
    scene = source.load(sequence_id(3, 0))
    rated = [f for f in scene.frames if f.plan.rated_xy is not None]
    plan = rated[0].plan
    assert plan.rated_scores[0] == 10.0 and plan.rated_points.tolist() == [20, 20, 11]
    assert 4.0 <= plan.rated_scores[1] <= 10.0
    assert np.array_equal(plan.rated_xy[0], plan.future_xy)  # the expert's own future
    others = [f for f in scene.frames if f.plan.rated_xy is None]
    assert others and all(f.plan.rated_entries == 3 for f in others)  # -1 placeholders
    assert all(f.lidar is None and not f.agents_labelled for f in scene.frames)
    assert all(f.intent in (1, 2, 3) for f in scene.frames)


def test_the_index_is_kept_and_a_changed_shard_or_corrupt_cache_rebuilds_it(
    export, tmp_path, caplog
):
    cache = tmp_path / "cache"
    first = index_shards(export, cache)
    files = list((cache / "wod-e2e").glob("*.npz"))
    assert len(files) == 1
    again = index_shards(export, cache)
    assert np.array_equal(first.offset, again.offset)
    files[0].write_bytes(files[0].read_bytes()[:100])  # truncated
    with caplog.at_level(logging.WARNING):
        rebuilt = index_shards(export, cache)
    assert "rebuilding" in caplog.text
    assert np.array_equal(rebuilt.offset, first.offset)
    copy = tmp_path / "copy"
    copy.mkdir()
    for p in discover_shards(export):
        (copy / p.name).write_bytes(p.read_bytes())
    index_shards(copy, cache)
    shard = discover_shards(copy)[0]
    records = [d for _, d in iter_records(shard)]
    write_records(shard, records[:-1])  # a frame fewer
    assert len(index_shards(copy, cache).offset) == len(first.offset) - 1


def test_a_name_not_at_the_front_of_the_record_is_still_found(tmp_path):
    context = Message().string(1, "ab" * 16 + "-4")
    frame = Message().message(1, context)
    data = Message().int(7, 1).message(1, frame).serialize()  # intent first
    assert frame_name_prefix(data) is None
    write_records(tmp_path / "val_x.tfrecord-00000-of-00001", [data])
    index = index_shards(tmp_path, tmp_path / "cache")
    assert index.sequences() == ["ab" * 16] and index.frame.tolist() == [4]


def test_hostile_shards_name_the_file_and_byte(export, tmp_path):
    shard = discover_shards(export)[0]
    bad = tmp_path / "bad"
    bad.mkdir()
    raw = shard.read_bytes()
    (bad / shard.name).write_bytes(raw[: len(raw) - 10])  # cut inside the last record
    with pytest.raises(SourceError, match=rf"{shard.name}: truncated record at byte \d+"):
        index_shards(bad, tmp_path / "cache")
    flipped = bytearray(raw)
    flipped[5] ^= 0xFF  # the first record's length
    (bad / shard.name).write_bytes(bytes(flipped))
    with pytest.raises(SourceError, match="bad length CRC at byte 0"):
        index_shards(bad, tmp_path / "cache")


def test_a_frame_stored_twice_or_frames_far_apart_fail_their_sequence_only(export, tmp_path):
    shards = discover_shards(export)
    records = [d for p in shards for _, d in iter_records(p)]
    by_seq: dict[str, list] = {}
    for d in records:
        f = decode_frame(d, "t")
        by_seq.setdefault(f.sequence, []).append((f.index, d))
    b, a, c = sorted(by_seq, key=lambda k: -len(by_seq[k]))  # b: the longest (25 frames)
    root = tmp_path / "hostile"
    root.mkdir()
    dup = [d for _, d in by_seq[a]] + [by_seq[a][0][1]]
    frames_b = [d for _, d in sorted(by_seq[b], key=lambda p: p[0])]
    gap = frames_b[:2] + frames_b[-2:]  # 2.2 s between the second and the third
    good = [d for _, d in by_seq[c]]
    write_records(root / "val_1.tfrecord-00000-of-00001", dup + gap + good)
    src = WaymoE2ESource(root, index_cache=tmp_path / "cache")
    with pytest.raises(SourceError, match=rf"sequence {a}: frame \d+ is stored twice .*at byte"):
        src.load(a)
    with pytest.raises(SourceError, match=rf"sequence {b}: frames \d+ and \d+ are 2.2 s apart"):
        src.load(b)
    assert len(src.load(c).frames) == len(good)


def test_a_corrupt_record_payload_is_caught_by_its_crc(export, tmp_path):
    shard = discover_shards(export)[0]
    raw = bytearray(shard.read_bytes())
    (length,) = struct.unpack("<Q", raw[:8])
    raw[12 + length // 2] ^= 0x01  # inside the first record's data (its images)
    root = tmp_path / "crc"
    root.mkdir()
    (root / shard.name).write_bytes(bytes(raw))
    src = WaymoE2ESource(root, index_cache=tmp_path / "cache")
    name = decode_frame(bytes(next(iter_records(shard))[1]), "t").sequence
    with pytest.raises(SourceError, match=rf"{shard.name}: bad data CRC in the record at byte 0"):
        src.load(name)


def test_records_say_what_the_source_lacks_and_score_rfs(export, tmp_path):
    out = tmp_path / "shards"
    result = build_shards(
        BuildConfig(out=out, source="waymo-e2e", root=export, index_cache=tmp_path / "c")
    )
    assert not result.errors and result.records > 0
    from nova_data.reading.check import validate_dataset

    assert validate_dataset(out) == []
    cols = [
        "dataset",
        "split",
        "depth_available",
        "map_available",
        "agents_available",
        "goal_intent",
        "source_frame_name",
        "rated_xy",
        "scenario_cluster",
        "depth_valid",
        "source_file",
    ]
    ds = ShardDataset(out, transform=None, columns=cols)
    rows = [ds[i] for i in range(len(ds))]
    assert {r["dataset"] for r in rows} == {"waymo_e2e"} and {r["split"] for r in rows} == {"val"}
    assert not any(
        r["depth_available"] or r["map_available"] or r["agents_available"] for r in rows
    )
    assert not any(np.any(r["depth_valid"]) for r in rows)
    assert {r["source_file"] for r in rows} == {p.name for p in discover_shards(export)}
    assert sum(r["rated_xy"] is not None for r in rows) == 3
    assert {r["scenario_cluster"] for r in rows} <= {"Intersections", "Construction", "Pedestrian"}
    src = WaymoE2ESource(export, index_cache=tmp_path / "c")
    intents = {f.token: f.intent for n in src.scene_names() for f in src.load(n).frames}
    assert all(r["goal_intent"] == intents[r["source_frame_name"]] for r in rows)
    rfs = score_rater_feedback(out, {})
    expert = rfs["expert (logged future)"]
    # The definition: the logged future is the top-rated trajectory (score 10) itself.
    assert expert["frames"] == 3 and expert["rfs"] == 10.0 and expert["ade_5s_m"] == 0.0
    assert expert["excluded"]["placeholder_only_frames"] == len(rows) - 3


def test_the_test_split_has_no_future_and_still_aligns(tmp_path):
    root = tmp_path / "test"
    traps = E2ETraps(shuffle=False)
    export_wod_e2e(
        root,
        TownConfig(scene_duration_s=1.5),
        1,
        1,
        split="testing",
        shards=1,
        image_scale=SCALE,
        traps=traps,
    )
    src = WaymoE2ESource(root, index_cache=tmp_path / "c")
    (name,) = src.scene_names()
    assert src.log_of(name)["split"] == "testing"
    scene = src.load(name)
    assert all(f.plan.future_xy is None and f.plan.rated_entries == 0 for f in scene.frames)
    assert scene.ego_track.timestamps_us[-1] == scene.frames[-1].timestamp_us


def test_both_formats_build_and_inspect_and_export_read_the_parquet_side(export, tmp_path):
    from nova_data.reading.inspect_sheet import records_from_dataset

    out = tmp_path / "both"
    cfg = BuildConfig(
        out=out, source="waymo-e2e", root=export, index_cache=tmp_path / "c", format="both"
    )
    result = build_shards(cfg)
    assert not result.errors
    name = sequence_id(3, 0)
    rows = records_from_dataset(out, episode_id=name)  # the MCAP mirror is not Parquet
    assert rows and {r["episode_id"] for r in rows} == {name}
    from nova_data.export.run import ExportConfig, export

    # The export counts the Parquet shards' rows, not the mirror's as well.
    done = export(ExportConfig(shards=out, out=tmp_path / "llava", to="llava"))
    assert done.records == {"val": result.records}


def test_the_reader_is_a_source_and_selects_sequences_as_the_others_do(source, tmp_path):
    from nova_data.sources.protocol import Source

    assert isinstance(source, Source)
    names = source.scene_names()
    listed = tmp_path / "scenes.txt"
    listed.write_text(f"{names[1]}\n\n{names[0]}\n")
    assert source.scene_names(listed) == names[:2]
    assert source.scene_names(f"{names[2]},{names[0]}") == [names[0], names[2]]
    with pytest.raises(SourceError, match="unknown sequence\\(s\\) nope"):
        source.scene_names(["nope"])


def test_training_frames_have_no_preference_entries_and_past_states_no_z(tmp_path):
    root = tmp_path / "train"
    export_wod_e2e(
        root, TownConfig(scene_duration_s=1.0), 4, 1, split="training", shards=1, image_scale=SCALE
    )
    (shard,) = discover_shards(root)
    assert shard.name.startswith("training_202504031202_202504151040.tfrecord-00000-of-00001")
    frames = [decode_frame(d, "t") for _, d in iter_records(shard)]
    assert all(len(f.past.z) == 0 and len(f.past.x) == 16 for f in frames)  # as in the release
    assert all(f.preferences == () and len(f.future.x) == 20 for f in frames)
    src = WaymoE2ESource(root, index_cache=tmp_path / "c")
    (name,) = src.scene_names()
    assert src.log_of(name)["split"] == "training"
    scene = src.load(name)
    assert all(f.plan.rated_entries == 0 and f.plan.rated_xy is None for f in scene.frames)
    assert all(f.plan.future_xy.shape == (20, 2) for f in scene.frames)


def _length(payload: bytes) -> bytes:
    """A length prefix: base-128, low bits first, high bit = more to come (up to 2 bytes)."""
    n = len(payload)
    assert n < 1 << 14
    return bytes([n]) if n < 128 else bytes([n & 0x7F | 0x80, n >> 7])


def test_a_frame_written_by_hand_from_the_proto_decodes():
    """An E2EDFrame assembled byte by byte from end_to_end_driving_data.proto's and
    dataset.proto's field numbers (keys as hex), independent of the town's writer."""
    name = b"ab" * 16 + b"-7"
    cal_values = b"".join(struct.pack("<d", v) for v in (100.0, 101.0, 50.0, 40.0))
    cal_fields = b"".join(bytes.fromhex("11") + cal_values[i : i + 8] for i in range(0, 32, 8))
    extrinsic = bytes.fromhex("0a8001") + np.eye(4).astype("<f8").tobytes()  # packed, 128 B
    calibration = (
        bytes.fromhex("0801")  # name (1) = FRONT
        + cal_fields  # intrinsic (2): one fixed64 each, as protoc writes proto2
        + bytes.fromhex("1a83")
        + bytes([1])
        + extrinsic  # extrinsic (3), 131 bytes
        + bytes.fromhex("20c801")  # width (4) = 200
        + bytes.fromhex("2864")  # height (5) = 100
    )
    context = bytes.fromhex("0a22") + name + bytes.fromhex("12") + _length(calibration)
    context += calibration
    image = bytes.fromhex("0801") + bytes.fromhex("1204") + b"\xff\xd8\xff\xd9"
    frame = bytes.fromhex("0a") + _length(context) + context  # context (1)
    frame += bytes.fromhex("1000")  # timestamp_micros (2) = 0
    frame += bytes.fromhex("22") + _length(image) + image  # images (4)
    past = bytes.fromhex("0a08") + np.array([-1.0, 0.0], "<f4").tobytes()  # pos_x
    past += bytes.fromhex("1208") + np.zeros(2, "<f4").tobytes()  # pos_y
    past += bytes.fromhex("2208") + np.array([4.0, 4.0], "<f4").tobytes()  # vel_x
    past += bytes.fromhex("2a08") + np.array([0.0, 3.0], "<f4").tobytes()  # vel_y
    pref = bytes.fromhex("0a04") + np.float32(2.5).tobytes() + bytes.fromhex("1204")
    pref += np.float32(0.5).tobytes() + bytes.fromhex("45") + np.float32(7.0).tobytes()
    data = (
        bytes.fromhex("0a")
        + _length(frame)
        + frame  # frame (1)
        + bytes.fromhex("32")
        + _length(past)
        + past  # past_states (6)
        + bytes.fromhex("3802")  # intent (7) = GO_LEFT
        + bytes.fromhex("42")
        + _length(pref)
        + pref  # preference_trajectories (8)
        + bytes.fromhex("4200")  # an empty entry: a placeholder without points or score
    )
    assert frame_name_prefix(data) == name.decode()
    f = decode_frame(data, "hand-built")
    assert (f.sequence, f.index, f.intent, f.timestamp_us) == ("ab" * 16, 7, 2, 0)
    cal = f.calibrations[1]
    assert cal.intrinsic == (100.0, 101.0, 50.0, 40.0) and (cal.width, cal.height) == (200, 100)
    assert np.array_equal(cal.extrinsic, np.eye(4)) and f.image_names == (1,)
    assert f.past.x.tolist() == [-1.0, 0.0] and f.past.vy.tolist() == [0.0, 3.0]
    assert f.future is None
    assert len(f.preferences) == 2 and f.preferences[0].score == 7.0
    assert f.preferences[0].xy.tolist() == [[2.5, 0.5]] and f.preferences[1].score is None
    from nova_data.sources.waymo_e2e.protos import camera_jpeg

    assert camera_jpeg(data, 1, "hand-built") == b"\xff\xd8\xff\xd9"


def test_source_hashes_are_off_by_default_for_wod_e2e_and_on_when_asked(export, tmp_path):
    from click.testing import CliRunner
    from nova_data_cli.main import cli

    def episodes(out):
        return json.loads((out / "manifest.json").read_text())["episodes"]

    args = ["build-shards", "--source", "waymo-e2e", "--root", str(export), "--workers", "1"]
    args += ["--scenes", sequence_id(3, 0), "--index-cache", str(tmp_path / "c")]
    for extra, hashed in (([], False), (["--source-hashes"], True)):
        out = tmp_path / f"out{len(extra)}"
        result = CliRunner().invoke(cli, [*args, "--out", str(out), *extra])
        assert result.exit_code == 0, result.output
        (episode,) = episodes(out)
        assert ("source_files" in episode) == hashed
    files = episode["source_files"]
    assert files and all("tfrecord" in f["path"] and len(f["sha256"]) == 64 for f in files)
