"""What ``nova-data export`` writes: :class:`ExportConfig`, each setting declared once
(:mod:`nova_data.config.settings`: export's options are made from it)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, like, name_list, setting
from nova_data.errors import ConfigError
from nova_data.export.conversation import VIEWS
from nova_data.export.files import HF_SPLITS

__all__ = ["FORMATS", "SUBMISSION", "ExportConfig", "ExportRequest"]

FORMATS = ("llava", "sharegpt", "hf")
# export's --to also writes a WOD-E2E challenge submission (the harness's).
SUBMISSION = "wod-e2e-submission"


@dataclass(frozen=True)
class ExportConfig:
    """``splits``: the dataset's split names to export (train / val / test; () = every
    split that has records); ``limit``: at most this many records per split, the first
    in the dataset's order; ``views``: images per conversation (camera, map, depth);
    ``waypoints``: the answer also gives the future waypoints; ``tokenizer``: a Hugging
    Face tokenizer.json whose counts the token report gives beside the built-in count."""

    shards: Path = setting(help="Dataset folder (build-shards output).", cli=None)
    out: Path = setting(help="Folder to write.", cli=CliForm(path="folder", required=True))
    # export's --to offers these and the WOD-E2E submission (ExportRequest).
    to: str = setting(help="Conversation layout.", choices=FORMATS, cli=None)
    splits: tuple[str, ...] = setting(
        (),
        "Splits to export, comma-separated (train,val,test) [default: every split].",
        choices=tuple(HF_SPLITS),
        cli=CliForm(flag="--split", default=None, parse=name_list),
    )
    limit: int | None = setting(
        None, "At most this many records per split (the first, in the dataset's order).", low=1
    )
    template: Path | None = setting(
        None,
        "Conversation template (JSON, the keys of schemas/conversation.v1.json; the same "
        "file for export and for scoring its answers) [default: the built-in one].",
        cli=CliForm(path="file"),
    )
    views: tuple[str, ...] = setting(
        ("camera",),
        "Images per conversation, comma-separated: camera, map (the raster in colour), "
        "depth (the depth image in grey).",
        choices=VIEWS,
        cli=CliForm(default="camera", parse=name_list),
    )
    waypoints: bool = setting(False, "The answer also gives the future waypoints (m, ego frame).")
    map_text: bool = setting(
        False,
        "The user turn also says in words what the map's vectors show (lanes going the "
        "car's way, the next junction, crossing and stop line ahead); needs shards built "
        "with --map-vectors.",
    )
    workers: int = setting(
        1, "Processes writing the parts (the output does not depend on it).", low=1
    )
    part_records: int = setting(
        256, "Records per resumable part (a rerun redoes only the unfinished parts).", low=1
    )
    tokenizer: Path | None = setting(
        None,
        "A Hugging Face tokenizer.json to count tokens with (the tokenizers extra); "
        "without it the report gives the built-in count, labelled as such.",
        cli=CliForm(path="file"),
    )

    def __post_init__(self) -> None:
        check_declared(self)  # the format, split and view names, the bounds
        if not self.views:
            raise ConfigError(f"views: choose from {list(VIEWS)}")


@dataclass(frozen=True)
class ExportRequest:
    """What ``nova-data export`` is asked beside the conversations' settings: the layout
    (a conversation format, or a WOD-E2E submission) and the token report."""

    to: str = like(
        ExportConfig,
        "to",
        help="llava: <split>.json + images/; sharegpt: LLaMA-Factory's layout + "
        "dataset_info.json; hf: a Hugging Face datasets folder (Parquet + README.md); "
        "wod-e2e-submission: the WOD-E2E challenge's submission protos of a method's plans "
        "(+ .tar.gz).",
        choices=(*FORMATS, SUBMISSION),
        cli=CliForm(required=True),
    )
    report: bool = setting(False, "Print the token counts of each turn (min / median / max).")

    def __post_init__(self) -> None:
        check_declared(self)
