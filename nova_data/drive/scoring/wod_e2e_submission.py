"""WOD-E2E challenge submissions: ``E2EDChallengeSubmission`` protos, written and read back.

Field numbers from waymo_open_dataset's end_to_end_driving_submission.proto
(shared/reference/wod-e2e-format.md section 7): E2EDChallengeSubmission predictions 1
(repeated FrameTrajectoryPredictions), submission_type 2 (1 = E2ED_SUBMISSION),
account_name 3, unique_method_name 4, authors 5 (repeated), affiliation 6, description 7,
method_link 8, uses_public_model_pretraining 11 (bool), num_model_parameters 12 (string,
"200K"), public_model_names 13 (repeated). FrameTrajectoryPredictions: frame_name 1,
trajectory 2 (TrajectoryPrediction: pos_x 1, pos_y 2, packed float).

Each shard file holds one serialized submission (``<method>.binproto-NNNNN-of-NNNNN``, the
naming the challenge's server parses); the folder is packed into ``<method>.tar.gz``.
Every file is read back with the project's wire decoder and compared with what was meant
before the archive is made.
"""

from __future__ import annotations

import io
import os
import re
import tarfile
import uuid
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.errors import ConfigError, ShardError
from nova_data.formats.protobuf_wire import Message, decode_fields

__all__ = [
    "SubmissionMeta",
    "decode_submission",
    "encode_submission",
    "frame_predictions",
    "read_frame_list",
    "write_submission",
]

E2ED_SUBMISSION = 1
WAYPOINTS = 20


@dataclass(frozen=True)
class SubmissionMeta:
    """The submission's metadata, named as the proto names them."""

    account_name: str
    unique_method_name: str
    uses_public_model_pretraining: bool
    num_model_parameters: str
    authors: tuple[str, ...] = ()
    affiliation: str = ""
    description: str = ""
    method_link: str = ""
    public_model_names: tuple[str, ...] = field(default_factory=tuple)

    @classmethod
    def from_mapping(cls, raw: dict[str, Any], where: str) -> SubmissionMeta:
        """From a parsed TOML / JSON table; ConfigError names the file and key."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
        required = ("account_name", "unique_method_name", "uses_public_model_pretraining")
        missing = [k for k in (*required, "num_model_parameters") if k not in raw]
        if missing:
            raise ConfigError(f"{where}: missing required key(s) {missing}")
        out: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in raw:
                continue
            value = raw[f.name]
            if f.name == "uses_public_model_pretraining":
                if not isinstance(value, bool):
                    raise ConfigError(f"{where}: {f.name} must be true or false")
            elif f.name in ("authors", "public_model_names"):
                if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                    raise ConfigError(f"{where}: {f.name} must be a list of strings")
                value = tuple(value)
            elif not isinstance(value, str) or (f.name in required and not value.strip()):
                raise ConfigError(f"{where}: {f.name} must be a non-empty string")
            out[f.name] = value
        if not re.fullmatch(r"\d+(\.\d+)?[KMBT]?", out["num_model_parameters"]):
            raise ConfigError(
                f"{where}: num_model_parameters {out['num_model_parameters']!r} is not a "
                "count such as 200K, 1.5M or 7B"
            )
        return cls(**out)


def encode_submission(meta: SubmissionMeta, predictions: list[tuple[str, NDArray]]) -> bytes:
    """One serialized E2EDChallengeSubmission of ``predictions`` ((frame name, (20, 2)
    x, y in the frame's ego frame, m) pairs)."""
    msg = Message()
    for name, xy in predictions:
        xy = np.asarray(xy, np.float64)
        # Finite as stored: the protos hold float32, where 1e300 m is inf.
        finite32 = np.all(np.isfinite(xy)) and np.all(np.abs(xy) <= np.finfo(np.float32).max)
        if xy.shape != (WAYPOINTS, 2) or not finite32:
            raise ShardError(
                f"frame {name}: a submission needs 20 (x, y) waypoints finite in float32"
            )
        traj = Message().bytes(1, xy[:, 0].astype("<f4").tobytes())
        traj.bytes(2, xy[:, 1].astype("<f4").tobytes())
        msg.message(1, Message().string(1, name).message(2, traj))
    msg.int(2, E2ED_SUBMISSION).string(3, meta.account_name).string(4, meta.unique_method_name)
    for author in meta.authors:
        msg.string(5, author)
    for number, value in ((6, meta.affiliation), (7, meta.description), (8, meta.method_link)):
        if value:
            msg.string(number, value)
    msg.bool(11, meta.uses_public_model_pretraining).string(12, meta.num_model_parameters)
    for name in meta.public_model_names:
        msg.string(13, name)
    return msg.serialize()


def _text(value) -> str:
    return bytes(value).decode()


def decode_submission(data: bytes, where: str = "submission") -> dict[str, Any]:
    """A serialized submission as ``{"meta": {...}, "predictions": [(name, (20, 2))],
    "submission_type": int}``, read with the project's wire decoder."""
    meta: dict[str, Any] = {"authors": [], "public_model_names": []}
    preds, kind = [], 0
    names = {3: "account_name", 4: "unique_method_name", 6: "affiliation", 7: "description"}
    names.update({8: "method_link", 12: "num_model_parameters"})
    for number, _, value in decode_fields(data, where):
        if number == 1:
            name, xs, ys = "", np.zeros(0), np.zeros(0)
            for n, _, v in decode_fields(value, f"{where} prediction"):
                if n == 1:
                    name = _text(v)
                elif n == 2:
                    for m, _, w in decode_fields(v, f"{where} trajectory"):
                        arr = np.frombuffer(bytes(w), "<f4").astype(np.float64)
                        xs, ys = (arr, ys) if m == 1 else (xs, arr)
            preds.append((name, np.stack([xs, ys], 1) if len(xs) == len(ys) else None))
        elif number == 2:
            kind = int(value)
        elif number in names:
            meta[names[number]] = _text(value)
        elif number == 5:
            meta["authors"].append(_text(value))
        elif number == 11:
            meta["uses_public_model_pretraining"] = bool(value)
        elif number == 13:
            meta["public_model_names"].append(_text(value))
    return {"meta": meta, "predictions": preds, "submission_type": kind}


def read_frame_list(path: Path) -> list[str]:
    """Frame names from the release's ``test_sequence_frames_for_submission.json`` (its
    layout is not documented: a list of names, or an object of sequence id -> frame
    indices or names, are read)."""
    import json

    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not readable JSON ({exc})") from exc
    if isinstance(data, list) and all(isinstance(v, str) for v in data):
        return list(data)
    if isinstance(data, dict):
        out = []
        for seq, frames in data.items():
            frames = frames if isinstance(frames, list) else [frames]
            for f in frames:
                if isinstance(f, int) and not isinstance(f, bool):
                    out.append(f"{seq}-{f}")
                elif isinstance(f, str):
                    out.append(f if "-" in f else f"{seq}-{f}")
                else:
                    raise ConfigError(f"{path}: sequence {seq}: {f!r} is not a frame")
        return out
    raise ConfigError(f"{path}: expected a list of frame names or sequence id -> frames")


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_submission(
    out_dir: Path,
    meta: SubmissionMeta,
    predictions: list[tuple[str, NDArray]],
    *,
    frames_per_shard: int = 5000,
) -> Path:
    """Write the shards and the archive into ``out_dir``; returns the archive's path.

    Every shard is decoded back and compared (names, float32 waypoints, metadata) before
    the archive is made; a mismatch raises ShardError naming the shard.
    """
    if not predictions:
        raise ShardError("no frame to submit")
    seen: set[str] = set()
    for name, _ in predictions:
        if name in seen:
            raise ShardError(f"frame {name} is predicted twice")
        seen.add(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = [
        predictions[i : i + frames_per_shard] for i in range(0, len(predictions), frames_per_shard)
    ]
    method = re.sub(r"[^A-Za-z0-9_.-]", "_", meta.unique_method_name)
    paths = []
    for k, part in enumerate(parts):
        path = out_dir / f"{method}.binproto-{k:05d}-of-{len(parts):05d}"
        data = encode_submission(meta, part)
        _write_atomic(path, data)
        back = decode_submission(path.read_bytes(), str(path))
        want = [(n, np.asarray(xy, np.float64).astype("<f4").astype(np.float64)) for n, xy in part]
        same = back["submission_type"] == E2ED_SUBMISSION and len(back["predictions"]) == len(want)
        same = same and all(
            a == c and b is not None and np.all(np.isfinite(b)) and np.array_equal(b, d)
            for (a, b), (c, d) in zip(back["predictions"], want)
        )
        same = same and back["meta"]["account_name"] == meta.account_name
        same = same and back["meta"]["num_model_parameters"] == meta.num_model_parameters
        if not same:
            raise ShardError(f"{path}: does not read back as written")
        paths.append(path)
    archive = out_dir / f"{method}.tar.gz"
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for path in paths:
            tar.add(path, arcname=path.name)
    _write_atomic(archive, buffer.getvalue())
    return archive


SUBMISSION_COLUMNS = (
    "record_id",
    "split",
    "source_frame_name",
    "speed_mps",
    "future_xyyaw",
    "source_future_xy",
    "source_speed_mps",
)


def frame_predictions(
    rows: list[dict[str, Any]],
    plans: dict[str, NDArray],
    step_s: float,
    *,
    splits: tuple[str, ...] = (),
    frames: list[str] | None = None,
) -> list[tuple[str, NDArray[np.float64]]]:
    """(frame name, (20, 2) waypoints) of every record with a source frame name (in
    ``splits`` when given; the ``frames`` named when given), from ``plans`` (record id ->
    a plan :func:`plan_waypoints` reads, or (20, 2) already). A named frame the shards do
    not hold, or a frame without a usable plan, is a ShardError naming how many and which."""
    from nova_data.drive.scoring.rater_feedback import plan_waypoints

    named = [r for r in rows if r.get("source_frame_name") and (not splits or r["split"] in splits)]
    if not named:
        raise ShardError("no record names a source frame (WOD-E2E shards, contract v4)")
    by_name = {r["source_frame_name"]: r for r in named}
    if frames is not None:
        missing = [f for f in frames if f not in by_name]
        if missing:
            raise ShardError(
                f"{len(missing)} frame(s) of the frame list are not in the shards: "
                f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}"
            )
        chosen = [by_name[f] for f in frames]
    else:
        chosen = sorted(named, key=lambda r: r["source_frame_name"])
    out, unplanned = [], []
    for r in chosen:
        plan = plans.get(r["record_id"])
        xy = None
        if plan is not None:
            plan = np.asarray(plan, np.float64)
            xy = plan if plan.shape == (WAYPOINTS, 2) else plan_waypoints(plan, step_s)
        if xy is None:
            unplanned.append(r["source_frame_name"])
        else:
            out.append((r["source_frame_name"], xy))
    if unplanned:
        raise ShardError(
            f"{len(unplanned)} frame(s) have no plan of 3 s or more: "
            f"{', '.join(unplanned[:5])}{' ...' if len(unplanned) > 5 else ''}"
        )
    return out
