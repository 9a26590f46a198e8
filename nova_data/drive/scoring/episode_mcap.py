"""Closed-loop episodes as an MCAP for Foxglove (``nova-data score --mcap``).

Episode i is placed at log time i x 1000 s + t. Topics (JSON, the Foxglove schemas of
:mod:`nova_data.sinks.foxglove_schemas`): ``/tf`` world -> ``<method>`` at every control
step (one frame per method, so all methods drive side by side in the 3D panel),
``/route`` (PosesInFrame, the planned route, at the episode start), ``/<method>/path``
(PosesInFrame, the path driven, at the episode end) and ``/outcome`` (Log: method,
episode, reason, SPL).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from nova_data.sinks.foxglove_mcap import FoxgloveMcapWriter

__all__ = ["EPISODE_SPACING_S", "write_episode_mcap"]

EPISODE_SPACING_S = 1000


def _slug(method: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", method.lower()).strip("-")


def _stamp(t_s: float) -> dict[str, int]:
    ns = round(t_s * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose(x: float, y: float, yaw: float) -> dict:
    return {
        "position": {"x": x, "y": y, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)},
    }


def write_episode_mcap(rows: list[dict], path: Path) -> int:
    """Write every method's episodes of ``rows`` (closed-loop summaries); message count."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    messages = []  # (t_s, topic, message)
    for r in rows:
        slug = _slug(r["method"])
        for e in r["episodes_detail"]:
            t0 = e["episode"] * EPISODE_SPACING_S
            traj = e["trajectory"]
            dt = e["time_s"] / max(len(traj) - 1, 1)
            for k, (x, y, yaw) in enumerate(traj):
                p = _pose(x, y, yaw)
                messages.append(
                    (
                        t0 + k * dt,
                        "/tf",
                        {
                            "timestamp": _stamp(t0 + k * dt),
                            "parent_frame_id": "world",
                            "child_frame_id": slug,
                            "translation": p["position"],
                            "rotation": p["orientation"],
                        },
                    )
                )
            end = t0 + e["time_s"]
            poses = [_pose(x, y, yaw) for x, y, yaw in traj]
            messages.append(
                (
                    end,
                    f"/{slug}/path",
                    {"timestamp": _stamp(end), "frame_id": "world", "poses": poses},
                )
            )
            messages.append(
                (
                    end,
                    "/outcome",
                    {
                        "timestamp": _stamp(end),
                        "level": 2 if e["success"] else 3,
                        "message": f"{r['method']} episode {e['episode']}: {e['reason']}, "
                        f"SPL {e['spl']:.2f}",
                        "name": slug,
                        "file": "",
                        "line": 0,
                    },
                )
            )
    if rows:
        for e in rows[0]["episodes_detail"]:
            t0 = e["episode"] * EPISODE_SPACING_S
            poses = [_pose(x, y, 0.0) for x, y in e["route_xy"]]
            messages.append(
                (t0, "/route", {"timestamp": _stamp(t0), "frame_id": "world", "poses": poses})
            )
    messages.sort(key=lambda m: (m[0], m[1]))
    schema_of = {"/tf": "foxglove.FrameTransform", "/outcome": "foxglove.Log"}
    with open(tmp, "wb") as fh:
        out = FoxgloveMcapWriter(fh, "nova-data score")
        for seq, (t_s, topic, msg) in enumerate(messages):
            schema = schema_of.get(topic, "foxglove.PosesInFrame")
            out.add_json(topic, schema, round(t_s * 1e9), msg, seq)
        out.finish()
    tmp.replace(path)
    return len(messages)
