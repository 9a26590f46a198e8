"""Render the contract as Markdown (docs/record-format.md is generated from this)."""

from __future__ import annotations

from nova_data.contract.arrow import arrow_schema
from nova_data.contract.spec import Contract, FieldSpec

__all__ = ["render_markdown"]

_KIND_TEXT = {
    "scalar": "scalar",
    "string": "string",
    "vector": "fixed-size list",
    "tensor": "raw tensor (fixed-size binary, little-endian)",
    "bits": "bit-packed bool (fixed-size binary)",
    "binary": "encoded bytes",
    "agents": "list of structs",
}


def _cell(text: str) -> str:
    return text.replace("|", "\\|") if text else "-"


def _shape(spec: FieldSpec) -> str:
    return "[" + ", ".join(str(s) for s in spec.shape) + "]" if spec.shape else "-"


def render_markdown(contract: Contract) -> str:
    """The full Markdown page for ``contract`` (deterministic: same contract, same text)."""
    schema = arrow_schema(contract)
    lines = [
        f"# Record format (contract v{contract.version})",
        "",
        f"<!-- Generated from schemas/record.v{contract.version}.json by "
        "`python tools/gen_record_doc.py`. "
        "Do not edit by hand: tests/contract/test_contract_doc.py fails when this page "
        "is stale. -->",
        "",
        contract.description,
        "",
        "Every shard embeds the contract JSON (`nova_data.contract`), its version "
        "(`nova_data.schema_version`) and the dimensions it was built with (`nova_data.dims`) "
        "in the Parquet schema metadata. Tensor and bit-plane columns carry `shape`, `dtype` "
        "and packing in their Arrow field metadata.",
        "",
        "## Dimensions",
        "",
        "| name | default | meaning |",
        "| --- | --- | --- |",
    ]
    for name, value in contract.dims.items():
        lines.append(f"| `{name}` | {value} | {_cell(contract.dim_descriptions.get(name, ''))} |")
    groups: list[str] = []
    for spec in contract.fields:
        if spec.group not in groups:
            groups.append(spec.group)
    for group in groups:
        lines += [
            "",
            f"## {group}",
            "",
            "| field | kind | dtype | shape | unit | frame | null | Arrow type | meaning |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for spec in (s for s in contract.fields if s.group == group):
            dtype = spec.encoding or spec.dtype or ("bool" if spec.kind == "bits" else "-")
            extra = []
            if spec.allowed:
                extra.append("one of " + ", ".join(f"`{a}`" for a in spec.allowed))
            if spec.minimum is not None or spec.maximum is not None:
                extra.append(f"range [{spec.minimum}, {spec.maximum}]")
            meaning = spec.description + (" (" + "; ".join(extra) + ")" if extra else "")
            lines.append(
                f"| `{spec.name}` | {_KIND_TEXT[spec.kind]} | {dtype} | {_shape(spec)} | "
                f"{_cell(spec.unit)} | {_cell(spec.frame)} | {'yes' if spec.nullable else 'no'} | "
                f"`{schema.field(spec.name).type}` | {_cell(meaning)} |"
            )
    lines += [
        "",
        "## Agent struct members",
        "",
        "| member | type |",
        "| --- | --- |",
    ]
    lines += [f"| `{name}` | {dtype} |" for name, dtype in contract.agent_fields]
    lines += [
        "",
        "## Decoding",
        "",
        "- raw tensor: `np.frombuffer(value, dtype='<' + dtype).reshape(shape)`.",
        "- bit-packed: `np.unpackbits(np.frombuffer(value, np.uint8), count=prod(shape), "
        "bitorder='little').reshape(shape).astype(bool)`.",
        "- `png16`: `cv2.imdecode(np.frombuffer(value, np.uint8), cv2.IMREAD_UNCHANGED)` or "
        "`np.asarray(PIL.Image.open(io.BytesIO(value)))` gives uint16; metres = value / 256, "
        "0 = no depth (any PNG reader: the row filter, `[depth] png_filter`, changes the "
        "bytes, not the values).",
        "- `nova_data.contract.table_to_records(table, load_contract())` does all of this.",
        "",
    ]
    return "\n".join(lines)
