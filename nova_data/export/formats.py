"""The three export layouts: what one part writes and how the parts become the files a
trainer reads. Entries are written as compact JSON, one per line, in record order."""

from __future__ import annotations

import hashlib
import json
import statistics
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.contract.manifest import Manifest
from nova_data.errors import ShardError
from nova_data.export.conversation import Conversation, Template, render
from nova_data.export.files import HF_SPLITS, atomic_file, safe_name, write_atomic
from nova_data.export.map_text import MAP_TEXT_COLUMNS
from nova_data.export.tokens import TokenCounter
from nova_data.export.views import view_image

__all__ = ["columns_needed", "dataset_meta", "token_report", "writer"]

TURNS = ("system", "user", "assistant")


def columns_needed(views: tuple[str, ...], waypoints: bool, map_text: bool = False) -> list[str]:
    """The record columns an export reads."""
    cols = ["record_id", "goal_prompt", "rationale", "steer_rad", "speed_mps", "past_speed_mps"]
    image = {"camera": "camera_jpeg", "map": "map_bits", "depth": "depth_u16"}
    cols += [image[v] for v in views]
    if waypoints:
        cols += ["future_xyyaw", "future_valid"]
    if map_text:
        cols += list(MAP_TEXT_COLUMNS)
    return cols


def dataset_meta(manifest: Manifest) -> dict[str, Any]:
    """What rendering needs from the manifest (plain values: sent to worker processes)."""
    motion = manifest.config.get("record", {}).get("motion", {})
    dims = manifest.dims
    return {
        "dataset": manifest.parts_digest or manifest.config_hash or None,
        "map_layers": list(manifest.map_layers),
        "past_dt_s": float(motion.get("past_dt_s", 0.5)),
        "image_wh": [int(dims["image_width"]), int(dims["image_height"])],
        "map_reach_m": _vector_reach(manifest),
    }


def _vector_reach(manifest: Manifest) -> float | None:
    """How far ahead the dataset's vector columns reach (m), None without vectors."""
    vectors = manifest.config.get("record", {}).get("map_vectors") or {}
    if manifest.schema_version < 5 or not vectors.get("enabled"):
        return None
    return float(vectors["range_x_m"])


def _part_file(split: str, part: int) -> str:
    """Where a llava / sharegpt part keeps its entries (one JSON line each)."""
    return f".export/{split}-{part:05d}.jsonl"


def _dumps(entry: dict[str, Any]) -> bytes:
    return json.dumps(entry, ensure_ascii=False, separators=(",", ":"), sort_keys=False).encode()


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class _Writer:
    """Shared by the layouts: conversations and view images of a part's records."""

    def __init__(self, cfg, template: Template, meta: dict[str, Any]) -> None:
        self.cfg, self.template, self.meta = cfg, template, meta
        self.out = Path(cfg.out)

    def _conversation(self, rec: dict[str, Any]) -> Conversation:
        return render(
            self.template,
            rec,
            views=self.cfg.views,
            map_layers=tuple(self.meta["map_layers"]),
            past_dt_s=self.meta["past_dt_s"],
            waypoints=self.cfg.waypoints,
            map_reach_m=self.meta["map_reach_m"] if self.cfg.map_text else None,
        )

    def _images(self, rec: dict[str, Any], conv: Conversation) -> list[tuple[str, bytes, str]]:
        """(view, bytes, file extension) per view of the conversation."""
        out = []
        for view in conv.views:
            data, ext = view_image(
                view,
                rec,
                self.template,
                map_layers=tuple(self.meta["map_layers"]),
                image_wh=tuple(self.meta["image_wh"]),
            )
            out.append((view, data, ext))
        return out

    def write_part(
        self, records: Iterable[dict[str, Any]], task: dict[str, Any], counter: TokenCounter
    ) -> tuple[dict[str, str], dict[str, dict[str, list[int]]]]:
        """Write the part; (files written -> sha256, token counts per turn and counter)."""
        tokens: dict[str, dict[str, list[int]]] = {t: {} for t in TURNS}
        items = []
        for rec in records:
            conv = self._conversation(rec)
            for turn in TURNS:
                for name, n in counter.count(getattr(conv, turn)).items():
                    tokens[turn].setdefault(name, []).append(n)
            # The images the user turn carries: each costs the model's own token count.
            tokens["user"].setdefault("images", []).append(len(conv.views))
            items.append((rec, conv, self._images(rec, conv)))
        return self._write(items, task), tokens

    def _write(self, items, task) -> dict[str, str]:
        raise NotImplementedError


class _JsonWriter(_Writer):
    """llava and sharegpt: image files beside, entries in ``.export/<split>-<k>.jsonl``."""

    def _entry(self, rec: dict[str, Any], conv: Conversation, images: list[str]) -> dict:
        raise NotImplementedError

    def _write(self, items, task) -> dict[str, str]:
        files, lines = {}, []
        for rec, conv, views in items:
            names = []
            for view, data, ext in views:
                name = f"images/{task['split']}/{safe_name(rec['record_id'])}_{view}.{ext}"
                write_atomic(self.out / name, data)
                files[name] = _sha(data)
                names.append(name)
            lines.append(_dumps(self._entry(rec, conv, names)))
        part = b"".join(line + b"\n" for line in lines)
        name = _part_file(task["split"], task["part"])
        write_atomic(self.out / name, part)
        files[name] = _sha(part)
        return files

    def finish(self, markers: list[dict[str, Any]], manifest, settings) -> list[str]:
        """``<split>.json`` per split: a JSON array of the parts' entries, streamed part by
        part (memory flat in the number of records), each part checked against its
        sha256 first, renamed into place when whole."""
        written = []
        for split in dict.fromkeys(m["task"]["split"] for m in markers):
            parts = [m for m in markers if m["task"]["split"] == split]
            with atomic_file(self.out / f"{split}.json") as fh:
                fh.write(b"[")
                first = True
                for m in parts:
                    name = _part_file(split, m["task"]["part"])
                    data = (self.out / name).read_bytes()
                    if _sha(data) != m["files"][name]:
                        raise ShardError(f"{self.out / name}: changed since it was written")
                    for line in data.splitlines():
                        fh.write(b"\n" if first else b",\n")
                        fh.write(line)
                        first = False
                fh.write(b"\n]\n")
            written.append(f"{split}.json")
        written += self._extra(written)
        return written

    def _extra(self, split_files: list[str]) -> list[str]:
        return []

    def _dataset_info(self, split_files: list[str], columns: dict, tags: dict) -> list[str]:
        """``dataset_info.json``: LLaMA-Factory's registry of each split file as
        ``nova_data_<split>`` (sharegpt formatting, these ``columns`` and ``tags``)."""
        info = {
            f"nova_data_{Path(name).stem}": {
                "file_name": name,
                "formatting": "sharegpt",
                "columns": columns,
                "tags": tags,
            }
            for name in split_files
        }
        write_atomic(self.out / "dataset_info.json", (json.dumps(info, indent=2) + "\n").encode())
        return ["dataset_info.json"]


class LlavaWriter(_JsonWriter):
    """LLaVA's instruction data: ``{"id", "image": [...], "conversations": [...]}``. LLaVA
    has no system turn: the system text opens the human turn. ``dataset_info.json``
    registers the splits for LLaMA-Factory too (its sharegpt reader with LLaVA's keys)."""

    def _extra(self, split_files: list[str]) -> list[str]:
        columns = {"messages": "conversations", "images": "image"}
        tags = {"role_tag": "from", "content_tag": "value", "user_tag": "human"}
        return self._dataset_info(split_files, columns, {**tags, "assistant_tag": "gpt"})

    def _entry(self, rec, conv, images) -> dict:
        return {
            "id": rec["record_id"],
            "image": images,
            "conversations": [
                {"from": "human", "value": f"{conv.system}\n{conv.user}"},
                {"from": "gpt", "value": conv.assistant},
            ],
        }


class ShareGPTWriter(_JsonWriter):
    """LLaMA-Factory's sharegpt layout (``messages`` with roles, ``images``) and the
    ``dataset_info.json`` that registers each split as ``nova_data_<split>``."""

    def _entry(self, rec, conv, images) -> dict:
        return {
            "id": rec["record_id"],
            "messages": [
                {"role": "system", "content": conv.system},
                {"role": "user", "content": conv.user},
                {"role": "assistant", "content": conv.assistant},
            ],
            "images": images,
        }

    def _extra(self, split_files: list[str]) -> list[str]:
        tags = {"role_tag": "role", "content_tag": "content", "user_tag": "user"}
        tags |= {"assistant_tag": "assistant", "system_tag": "system"}
        return self._dataset_info(split_files, {"messages": "messages", "images": "images"}, tags)


# The datasets library's features, in the list form every datasets version reads.
_HF_FEATURES = {
    "id": {"dtype": "string", "_type": "Value"},
    "images": [{"_type": "Image"}],
    "messages": [
        {
            "role": {"dtype": "string", "_type": "Value"},
            "content": [
                {
                    "type": {"dtype": "string", "_type": "Value"},
                    "text": {"dtype": "string", "_type": "Value"},
                    "index": {"dtype": "int64", "_type": "Value"},
                }
            ],
        }
    ],
    "steer_rad": {"dtype": "float32", "_type": "Value"},
    "speed_mps": {"dtype": "float32", "_type": "Value"},
}
IMAGES_LABEL = "images in the turn (each costs the model's own number of tokens)"
_CONTENT = pa.struct([("type", pa.string()), ("text", pa.string()), ("index", pa.int64())])
_HF_SCHEMA = pa.schema(
    [
        ("id", pa.string()),
        ("images", pa.list_(pa.struct([("bytes", pa.binary()), ("path", pa.string())]))),
        ("messages", pa.list_(pa.struct([("role", pa.string()), ("content", pa.list_(_CONTENT))]))),
        ("steer_rad", pa.float32()),
        ("speed_mps", pa.float32()),
    ],
    metadata={"huggingface": json.dumps({"info": {"features": _HF_FEATURES}})},
)


class HFWriter(_Writer):
    """A Hugging Face datasets folder: ``data/<split>-<k>-of-<n>.parquet`` (one per part;
    ``images`` as the datasets Image feature, ``messages`` in TRL's multimodal layout)
    and a README.md whose front matter declares the splits, with a dataset card."""

    def _path(self, task) -> str:
        split = HF_SPLITS[task["split"]]
        return f"data/{split}-{task['part']:05d}-of-{task['parts']:05d}.parquet"

    def _write(self, items, task) -> dict[str, str]:
        rows = {name: [] for name in _HF_SCHEMA.names}
        for rec, conv, views in items:
            rows["id"].append(rec["record_id"])
            rows["images"].append(
                [
                    {"bytes": data, "path": f"{safe_name(rec['record_id'])}_{view}.{ext}"}
                    for view, data, ext in views
                ]
            )
            # Each image block where the text named it, the token itself taken out: TRL's
            # processors add their own image tokens for each image block.
            user = [
                _text(part)
                if isinstance(part, str)
                else {"type": "image", "text": None, "index": part}
                for part in conv.user_parts()
            ]
            rows["messages"].append(
                [
                    {"role": "system", "content": [_text(conv.system)]},
                    {"role": "user", "content": user},
                    {"role": "assistant", "content": [_text(conv.assistant)]},
                ]
            )
            rows["steer_rad"].append(float(rec["steer_rad"]))
            rows["speed_mps"].append(float(rec["speed_mps"]))
        table = pa.Table.from_pydict(rows, schema=_HF_SCHEMA)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, compression="zstd", row_group_size=64)
        data = sink.getvalue().to_pybytes()
        name = self._path(task)
        write_atomic(self.out / name, data)
        return {name: _sha(data)}

    def finish(self, markers: list[dict[str, Any]], manifest, settings) -> list[str]:
        files = [name for m in markers for name in m["files"]]
        counts: dict[str, int] = {}
        for m in markers:
            split = HF_SPLITS[m["task"]["split"]]
            counts[split] = counts.get(split, 0) + m["task"]["stop"] - m["task"]["start"]
        write_atomic(self.out / "README.md", _card(counts, manifest, settings).encode())
        return [*files, "README.md"]


def _text(text: str) -> dict[str, Any]:
    return {"type": "text", "text": text, "index": None}


def _card(counts: dict[str, int], manifest: Manifest, settings: dict[str, Any]) -> str:
    """README.md: front matter declaring the splits, and the dataset card."""
    source = manifest.source
    kind = source.kind or "?"
    lines = ["---", "license: other", "configs:", "- config_name: default", "  data_files:"]
    for split in counts:
        lines += [f"  - split: {split}", f"    path: data/{split}-*"]
    lines += ["---", "", "# nova-data conversations", ""]
    lines += [
        "Driving records converted by nova-data (`nova-data export --to hf`) into",
        "conversations for vision-language trainers: a system turn, a user turn with the",
        "images and the goal, an assistant turn with a rationale and the action (steering",
        "in rad, speed in m/s).",
        "",
        "| | |",
        "| --- | --- |",
        f"| source | {kind} {source.version or ''} |".replace("  |", " |"),
        f"| build config hash | `{manifest.config_hash or '?'}` |",
        f"| record contract version | {manifest.schema_version} |",
        f"| converter version | {manifest.code_version or '?'} |",
        f"| views | {', '.join(settings['views'])} |",
        f"| waypoints in the answer | {'yes' if settings['waypoints'] else 'no'} |",
        f"| conversation template sha256 | `{settings['template'][:16]}` |",
    ]
    for split, n in counts.items():
        lines.append(f"| {split} records | {n:,} |")
    lines += [
        "",
        "## Licence",
        "",
        "These records are derived from the source dataset named above; its terms of use",
        "apply to them (nuScenes: CC BY-NC-SA 4.0 with its terms of use; the Waymo Open",
        "Dataset: its licence agreement; the synthetic town: no third-party terms). Check",
        "them before you share or train on this dataset.",
        "",
    ]
    return "\n".join(lines)


def writer(cfg, template: Template, meta: dict[str, Any]) -> _Writer:
    return {"llava": LlavaWriter, "sharegpt": ShareGPTWriter, "hf": HFWriter}[cfg.to](
        cfg, template, meta
    )


def token_report(markers: list[dict[str, Any]], labels: dict[str, str]) -> dict[str, Any]:
    """Per turn and counter: min / median / max tokens over the exported records, and the
    user turn's images (counter ``images``)."""
    report: dict[str, Any] = {"counters": {**labels, "images": IMAGES_LABEL}, "turns": {}}
    for turn in TURNS:
        per: dict[str, list[int]] = {}
        for m in markers:
            for name, values in m["tokens"][turn].items():
                per.setdefault(name, []).extend(values)
        report["turns"][turn] = {
            name: {"min": min(v), "median": statistics.median(v), "max": max(v)}
            for name, v in per.items()
            if v
        }
    return report
