"""Check records and tables against the contract, reporting *every* violation by field."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyarrow as pa

from nova_data.contract.arrow import METADATA_DIMS_KEY, arrow_schema, decode_value
from nova_data.contract.image_headers import jpeg_size, png_info
from nova_data.contract.spec import Contract, FieldSpec
from nova_data.errors import SchemaError

__all__ = ["check_record", "dims_from_schema", "validate_record", "validate_table"]

_NUMERIC_KINDS = {"b": "bool", "i": "int", "u": "int", "f": "float"}


def _check_range(spec: FieldSpec, values: np.ndarray) -> list[str]:
    problems = []
    if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
        problems.append(f"{spec.name}: contains NaN or infinite values")
        values = values[np.isfinite(values)]
    if values.size and spec.minimum is not None and values.min() < spec.minimum:
        problems.append(f"{spec.name}: value {values.min()} below minimum {spec.minimum}")
    if values.size and spec.maximum is not None and values.max() > spec.maximum:
        problems.append(f"{spec.name}: value {values.max()} above maximum {spec.maximum}")
    return problems


def _check_scalar(spec: FieldSpec, value: Any) -> list[str]:
    want = np.dtype(spec.dtype)
    if isinstance(value, bool | np.bool_) and want.kind != "b":
        return [f"{spec.name}: expected {spec.dtype}, got bool"]
    array = np.asarray(value)
    same_kind = _NUMERIC_KINDS.get(array.dtype.kind) == _NUMERIC_KINDS.get(want.kind)
    int_as_float = want.kind == "f" and array.dtype.kind in "iu"
    if array.shape != () or not (same_kind or int_as_float):
        return [f"{spec.name}: expected a {spec.dtype} scalar, got {type(value).__name__}"]
    if want.kind in "iu" and array.dtype.kind in "iu":
        info = np.iinfo(want)
        if not info.min <= int(array) <= info.max:
            return [f"{spec.name}: {int(array)} does not fit {spec.dtype}"]
    return _check_range(spec, array.astype(want).reshape(1))


def _check_array(spec: FieldSpec, value: Any, shape: tuple[int, ...]) -> list[str]:
    if not isinstance(value, np.ndarray):
        return [f"{spec.name}: expected a numpy array, got {type(value).__name__}"]
    want = "bool" if spec.kind == "bits" else spec.dtype
    problems = []
    if value.dtype != np.dtype(want):
        problems.append(f"{spec.name}: expected dtype {want}, got {value.dtype}")
    if value.shape != shape:
        problems.append(f"{spec.name}: expected shape {shape}, got {value.shape}")
    if not problems and spec.kind != "bits":
        problems += _check_range(spec, value)
    return problems


def _check_binary(spec: FieldSpec, value: Any, shape: tuple[int, ...]) -> list[str]:
    if not isinstance(value, bytes | bytearray | memoryview):
        return [f"{spec.name}: expected bytes, got {type(value).__name__}"]
    data = bytes(value)
    try:
        if spec.encoding == "jpeg":
            width, height, channels = jpeg_size(data)
            got = (height, width, channels)
        elif spec.encoding == "png16":
            width, height, depth, colour = png_info(data)
            if depth != 16 or colour != 0:
                return [f"{spec.name}: expected a 16-bit greyscale PNG, got depth {depth}"]
            got = (height, width)
        else:
            return []
    except ValueError as exc:
        return [f"{spec.name}: {exc}"]
    if shape and got != shape:
        return [f"{spec.name}: encoded image has shape {got}, expected {shape}"]
    return []


def _check_agents(spec: FieldSpec, value: Any, contract: Contract) -> list[str]:
    if not isinstance(value, list | tuple):
        return [f"{spec.name}: expected a list of agent dicts, got {type(value).__name__}"]
    problems = []
    names = [name for name, _ in contract.agent_fields]
    for index, agent in enumerate(value):
        missing = [n for n in names if n not in agent]
        if missing:
            problems.append(f"{spec.name}[{index}]: missing {missing}")
            continue
        for name, dtype in contract.agent_fields:
            item = agent[name]
            if dtype == "string":
                if not isinstance(item, str):
                    problems.append(f"{spec.name}[{index}].{name}: expected str")
            elif not isinstance(item, int | float | np.number) or not math.isfinite(float(item)):
                problems.append(f"{spec.name}[{index}].{name}: expected a finite number")
    return problems


def _check_field(
    spec: FieldSpec, value: Any, contract: Contract, dims: Mapping[str, int]
) -> list[str]:
    if value is None:
        return [] if spec.nullable else [f"{spec.name}: null in a non-nullable field"]
    shape = spec.resolved_shape(dims)
    if spec.kind == "string":
        if not isinstance(value, str):
            return [f"{spec.name}: expected str, got {type(value).__name__}"]
        if spec.allowed and value not in spec.allowed:
            return [f"{spec.name}: {value!r} not one of {list(spec.allowed)}"]
        return []
    if spec.kind == "scalar":
        return _check_scalar(spec, value)
    if spec.kind in ("vector", "tensor", "bits"):
        return _check_array(spec, value, shape)
    if spec.kind == "binary":
        return _check_binary(spec, value, shape)
    return _check_agents(spec, value, contract)


def validate_record(
    record: Mapping[str, Any], contract: Contract, dims: Mapping[str, int] | None = None
) -> list[str]:
    """Every violation of ``contract`` by ``record`` (memory form), as ``"field: problem"``.

    An empty list means the record conforms. Unknown extra fields are violations too,
    so a typo in a column name cannot slip through.
    """
    resolved = contract.resolve_dims(dims)
    problems: list[str] = []
    for spec in contract.fields:
        if spec.name not in record:
            problems.append(f"{spec.name}: missing")
            continue
        problems.extend(_check_field(spec, record[spec.name], contract, resolved))
    known = set(contract.names)
    problems.extend(
        f"{name}: not a field of contract v{contract.version}"
        for name in record
        if name not in known
    )
    return problems


def check_record(
    record: Mapping[str, Any], contract: Contract, dims: Mapping[str, int] | None = None
) -> None:
    """Raise :class:`SchemaError` listing every violation, naming the record id."""
    problems = validate_record(record, contract, dims)
    if problems:
        raise SchemaError(f"record {record.get('record_id', '?')!r} violates contract", problems)


def dims_from_schema(schema: pa.Schema) -> dict[str, int] | None:
    """The dims embedded in a table's schema metadata, or None if absent."""
    raw = (schema.metadata or {}).get(METADATA_DIMS_KEY)
    return None if raw is None else {k: int(v) for k, v in json.loads(raw).items()}


def validate_table(
    table: pa.Table, contract: Contract, dims: Mapping[str, int] | None = None
) -> list[str]:
    """Every violation in an Arrow table: column set and types, then each row's values.

    ``dims`` default to those embedded in the table's metadata. Row problems are
    prefixed with ``row <i> (<record_id>)``.
    """
    resolved = contract.resolve_dims(dims if dims is not None else dims_from_schema(table.schema))
    expected = arrow_schema(contract, resolved)
    problems: list[str] = []
    present = set(table.column_names)
    for field in expected:
        if field.name not in present:
            problems.append(f"{field.name}: column missing")
        elif not table.schema.field(field.name).type.equals(field.type):
            got = table.schema.field(field.name).type
            problems.append(f"{field.name}: column type {got}, expected {field.type}")
    problems.extend(
        f"{n}: column not in contract v{contract.version}"
        for n in table.column_names
        if n not in expected.names
    )
    if problems:
        return problems
    specs = {spec.name: spec for spec in contract.fields}
    columns = {name: table.column(name).to_pylist() for name in expected.names}
    for row in range(table.num_rows):
        record = {name: decode_value(specs[name], columns[name][row], resolved) for name in columns}
        prefix = f"row {row} ({record.get('record_id')})"
        problems.extend(f"{prefix} {p}" for p in validate_record(record, contract, resolved))
    return problems
