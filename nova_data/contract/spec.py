"""The record contract: field specifications loaded from ``schemas/record.v<N>.json``.

The JSON file is the single source of truth. This module only parses it into frozen
dataclasses and resolves symbolic shapes (``"map_size"``) against dimension values.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from nova_data.errors import SchemaError

__all__ = [
    "FIELD_KINDS",
    "SCHEMA_VERSION",
    "Contract",
    "FieldSpec",
    "load_contract",
]

# v2 added past_speed_mps, v3 the goal modes' columns and the ego box, v4 what sources
# without LiDAR or labels lack and the end-to-end planning labels (WOD-E2E); older shards read.
SCHEMA_VERSION = 5  # the newest; a build writes the oldest that holds what it asks for

# scalar: one numeric/bool value; string: UTF-8 text; vector: small fixed-size list;
# tensor: raw little-endian array as fixed-size binary; bits: bool array packed with
# numpy.packbits (little bit order) as fixed-size binary; binary: encoded file bytes
# (jpeg, png16); agents: list of structs (``agent_fields``).
FIELD_KINDS = ("scalar", "string", "vector", "tensor", "bits", "binary", "agents")


@dataclass(frozen=True)
class FieldSpec:
    """One column of the record.

    Attributes:
        name: column name.
        kind: one of :data:`FIELD_KINDS`.
        group: contract section (identity, camera, depth, map, goal, ...).
        description: meaning of the field.
        dtype: numpy dtype name for scalar/vector/tensor fields, else None.
        shape: symbolic or literal shape (dimension names are keys of ``Contract.dims``).
        unit, frame: documentation of the value's unit and coordinate frame.
        nullable: whether a record may carry null.
        encoding: ``jpeg`` or ``png16`` for binary fields.
        minimum, maximum: inclusive value range checked by the validator.
        allowed: allowed values of a string field.
        dictionary: whether Parquet should dictionary-encode this (repeated) string.
    """

    name: str
    kind: str
    group: str
    description: str
    dtype: str | None = None
    shape: tuple[int | str, ...] = ()
    unit: str = ""
    frame: str = ""
    nullable: bool = False
    encoding: str | None = None
    minimum: float | None = None
    maximum: float | None = None
    allowed: tuple[str, ...] = ()
    dictionary: bool = False

    def resolved_shape(self, dims: Mapping[str, int]) -> tuple[int, ...]:
        """The concrete shape, symbols replaced by ``dims`` values."""
        return tuple(int(dims[s]) if isinstance(s, str) else int(s) for s in self.shape)


@dataclass(frozen=True)
class Contract:
    """A versioned record contract.

    Attributes:
        version: schema version number (embedded in every shard).
        description: one-paragraph summary of the frames and conventions.
        fields: the columns, in order.
        dims: default dimension values (``map_size``: 256, ...).
        dim_descriptions: meaning of each dimension.
        agent_fields: (name, dtype) of each struct member of the ``agents`` column.
        raw: the JSON document as loaded (embedded verbatim in shard metadata).
    """

    version: int
    description: str
    fields: tuple[FieldSpec, ...]
    dims: Mapping[str, int]
    dim_descriptions: Mapping[str, str]
    agent_fields: tuple[tuple[str, str], ...]
    raw: Mapping[str, Any] = field(repr=False, compare=False)

    @property
    def names(self) -> tuple[str, ...]:
        """Field names in column order."""
        return tuple(f.name for f in self.fields)

    def field(self, name: str) -> FieldSpec:
        """The spec of field ``name``.

        Raises:
            SchemaError: no such field.
        """
        for spec in self.fields:
            if spec.name == name:
                return spec
        raise SchemaError(f"record contract v{self.version} has no field {name!r}")

    def resolve_dims(self, overrides: Mapping[str, int] | None = None) -> dict[str, int]:
        """Default dims updated with ``overrides``.

        Raises:
            SchemaError: an unknown dimension name or a non-positive value.
        """
        dims = dict(self.dims)
        for key, value in (overrides or {}).items():
            if key not in dims:
                raise SchemaError(f"unknown contract dimension {key!r}; known: {sorted(dims)}")
            if int(value) <= 0:
                raise SchemaError(f"contract dimension {key!r} must be positive, got {value}")
            dims[key] = int(value)
        return dims


def _parse_field(raw: Mapping[str, Any], dims: Mapping[str, int]) -> FieldSpec:
    name = raw.get("name", "?")
    kind = raw.get("kind")
    if kind not in FIELD_KINDS:
        raise SchemaError(f"contract field {name!r}: unknown kind {kind!r}")
    shape = tuple(raw.get("shape", ()))
    for dim in shape:
        if isinstance(dim, str) and dim not in dims:
            raise SchemaError(f"contract field {name!r}: shape uses unknown dimension {dim!r}")
    return FieldSpec(
        name=name,
        kind=kind,
        group=raw["group"],
        description=raw["description"],
        dtype=raw.get("dtype"),
        shape=shape,
        unit=raw.get("unit", ""),
        frame=raw.get("frame", ""),
        nullable=bool(raw.get("nullable", False)),
        encoding=raw.get("encoding"),
        minimum=raw.get("minimum"),
        maximum=raw.get("maximum"),
        allowed=tuple(raw.get("allowed", ())),
        dictionary=bool(raw.get("dictionary", False)),
    )


def contract_from_json(doc: Mapping[str, Any]) -> Contract:
    """Parse a contract document (the JSON of ``schemas/record.v<N>.json``)."""
    dims = {k: int(v) for k, v in doc["dims"].items()}
    fields = tuple(_parse_field(f, dims) for f in doc["fields"])
    names = [f.name for f in fields]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise SchemaError(f"contract v{doc.get('version')}: duplicate fields {duplicates}")
    return Contract(
        version=int(doc["version"]),
        description=doc["description"],
        fields=fields,
        dims=dims,
        dim_descriptions=dict(doc.get("dim_descriptions", {})),
        agent_fields=tuple((a["name"], a["dtype"]) for a in doc["agent_fields"]),
        raw=doc,
    )


def load_contract(version: int = SCHEMA_VERSION) -> Contract:
    """Load contract ``version`` from the installed ``schemas/`` data.

    Raises:
        SchemaError: no schema file for that version.
    """
    resource = resources.files("nova_data.schemas").joinpath(f"record.v{version}.json")
    if not resource.is_file():
        raise SchemaError(f"no record contract v{version} ({resource})")
    return contract_from_json(json.loads(resource.read_text(encoding="utf-8")))
