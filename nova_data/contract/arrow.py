"""The contract as a pyarrow schema, and the codec between records and Arrow tables.

A *record* is a ``dict[str, Any]`` in memory form:

- scalar: Python/numpy number or bool; string: ``str``; binary: ``bytes``;
- vector, tensor: numpy arrays of the field's dtype and shape;
- bits: numpy bool arrays of the field's shape (packed on the way to Arrow);
- agents: a list of dicts with the contract's ``agent_fields``.

Tensors and bit-planes are stored as fixed-size binary (nested fixed-size lists are
about 8x slower in Parquet); each such field carries its shape, dtype and packing in
the Arrow field metadata so any reader can decode it.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pyarrow as pa

from nova_data.contract.spec import Contract, FieldSpec
from nova_data.errors import SchemaError

__all__ = [
    "METADATA_CONTRACT_KEY",
    "METADATA_DIMS_KEY",
    "METADATA_VERSION_KEY",
    "arrow_schema",
    "decode_value",
    "encode_value",
    "records_to_table",
    "table_to_records",
]

METADATA_VERSION_KEY = b"nova_data.schema_version"
METADATA_CONTRACT_KEY = b"nova_data.contract"
METADATA_DIMS_KEY = b"nova_data.dims"

_ARROW_SCALARS = {
    "bool": pa.bool_(),
    "int8": pa.int8(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "string": pa.string(),
}


def _packed_size(shape: tuple[int, ...]) -> int:
    return (int(np.prod(shape)) + 7) // 8


def _arrow_type(spec: FieldSpec, dims: Mapping[str, int], contract: Contract) -> pa.DataType:
    shape = spec.resolved_shape(dims)
    if spec.kind == "scalar":
        return _ARROW_SCALARS[spec.dtype or ""]
    if spec.kind == "string":
        return pa.string()
    if spec.kind == "binary":
        return pa.binary()
    if spec.kind == "vector":
        return pa.list_(_ARROW_SCALARS[spec.dtype or ""], shape[0])
    if spec.kind == "tensor":
        return pa.binary(int(np.prod(shape)) * np.dtype(spec.dtype).itemsize)
    if spec.kind == "bits":
        return pa.binary(_packed_size(shape))
    members = [
        pa.field(name, _ARROW_SCALARS[dtype], nullable=False)
        for name, dtype in contract.agent_fields
    ]
    return pa.list_(pa.struct(members))


def _field_metadata(spec: FieldSpec, dims: Mapping[str, int]) -> dict[bytes, bytes]:
    meta = {
        b"kind": spec.kind,
        b"unit": spec.unit,
        b"frame": spec.frame,
        b"description": spec.description,
    }
    if spec.shape:
        meta[b"shape"] = json.dumps(list(spec.resolved_shape(dims)))
    if spec.dtype:
        meta[b"dtype"] = spec.dtype
    if spec.encoding:
        meta[b"encoding"] = spec.encoding
    if spec.kind == "bits":
        meta[b"packing"] = "numpy.packbits(flattened C order, bitorder=little)"
        meta[b"dtype"] = "bool"
    if spec.kind == "tensor":
        meta[b"byte_order"] = "little"
    return {k: v.encode("utf-8") for k, v in meta.items()}


def arrow_schema(
    contract: Contract,
    dims: Mapping[str, int] | None = None,
    metadata: Mapping[str, str] | None = None,
) -> pa.Schema:
    """The pyarrow schema of ``contract`` at dimensions ``dims`` (defaults filled in).

    The schema metadata carries the contract version, the contract JSON and the dims,
    plus any ``metadata`` given (for example map layer names and v_max).
    """
    resolved = contract.resolve_dims(dims)
    fields = [
        pa.field(
            spec.name,
            _arrow_type(spec, resolved, contract),
            nullable=spec.nullable,
            metadata=_field_metadata(spec, resolved),
        )
        for spec in contract.fields
    ]
    schema_meta = {
        METADATA_VERSION_KEY: str(contract.version).encode(),
        METADATA_CONTRACT_KEY: json.dumps(contract.raw, sort_keys=True).encode(),
        METADATA_DIMS_KEY: json.dumps(resolved, sort_keys=True).encode(),
    }
    for key, value in (metadata or {}).items():
        schema_meta[key.encode()] = value.encode()
    return pa.schema(fields, metadata=schema_meta)


def encode_value(spec: FieldSpec, value: Any, dims: Mapping[str, int]) -> Any:
    """One record value to its Arrow (Python) form; assumes the record was validated."""
    if value is None:
        return None
    if spec.kind == "tensor":
        return np.ascontiguousarray(value, dtype=np.dtype(spec.dtype).newbyteorder("<")).tobytes()
    if spec.kind == "bits":
        return np.packbits(np.asarray(value, dtype=bool).ravel(), bitorder="little").tobytes()
    if spec.kind == "vector":
        return np.asarray(value).tolist()
    if spec.kind == "scalar":
        return np.asarray(value).item()
    if spec.kind == "agents":
        return [dict(agent) for agent in value]
    return value


def decode_value(spec: FieldSpec, value: Any, dims: Mapping[str, int]) -> Any:
    """An Arrow (Python) value back to the record's memory form."""
    if value is None:
        return None
    shape = spec.resolved_shape(dims)
    if spec.kind == "tensor":
        dtype = np.dtype(spec.dtype).newbyteorder("<")
        return np.frombuffer(value, dtype=dtype).astype(spec.dtype).reshape(shape)
    if spec.kind == "bits":
        count = int(np.prod(shape))
        bits = np.unpackbits(np.frombuffer(value, dtype=np.uint8), count=count, bitorder="little")
        return bits.astype(bool).reshape(shape)
    if spec.kind == "vector":
        return np.asarray(value, dtype=spec.dtype)
    return value


def records_to_table(
    records: Iterable[Mapping[str, Any]],
    contract: Contract,
    dims: Mapping[str, int] | None = None,
    metadata: Mapping[str, str] | None = None,
) -> pa.Table:
    """Records (memory form) to an Arrow table with :func:`arrow_schema`.

    Raises:
        SchemaError: a record lacks a field (run the validator first for the full list).
    """
    schema = arrow_schema(contract, dims, metadata)
    resolved = contract.resolve_dims(dims)
    columns: dict[str, list[Any]] = {spec.name: [] for spec in contract.fields}
    for index, record in enumerate(records):
        for spec in contract.fields:
            if spec.name not in record:
                raise SchemaError(f"record {index}: missing field {spec.name!r}")
            columns[spec.name].append(encode_value(spec, record[spec.name], resolved))
    arrays = [pa.array(columns[f.name], type=f.type) for f in schema]
    return pa.Table.from_arrays(arrays, schema=schema)


def table_to_records(
    table: pa.Table, contract: Contract, dims: Mapping[str, int] | None = None
) -> list[dict[str, Any]]:
    """An Arrow table back to records (memory form); columns not in the contract are kept raw."""
    resolved = contract.resolve_dims(dims)
    specs = {spec.name: spec for spec in contract.fields}
    columns = {name: table.column(name).to_pylist() for name in table.column_names}
    out: list[dict[str, Any]] = []
    for row in range(table.num_rows):
        record: dict[str, Any] = {}
        for name, values in columns.items():
            spec = specs.get(name)
            record[name] = decode_value(spec, values[row], resolved) if spec else values[row]
        out.append(record)
    return out


def decode_columns(
    table: pa.Table, contract: Contract, dims: Mapping[str, int] | None = None
) -> dict[str, Any]:
    """Whole columns at once: tensors / bits / vectors / scalars as (n, ...) numpy arrays,
    other kinds as Python lists. The fast path of the datasets (one decode per row group)."""
    resolved = contract.resolve_dims(dims)
    specs = {spec.name: spec for spec in contract.fields}
    out: dict[str, Any] = {}
    n = table.num_rows
    for name in table.column_names:
        spec = specs.get(name)
        column = table.column(name).combine_chunks()
        if spec is None or spec.nullable or column.null_count:
            values = column.to_pylist()
            out[name] = [decode_value(spec, v, resolved) for v in values] if spec else values
            continue
        shape = spec.resolved_shape(resolved)
        if spec.kind in ("tensor", "bits"):
            width = column.type.byte_width
            raw = np.frombuffer(column.buffers()[1], np.uint8)
            raw = raw[column.offset * width : (column.offset + n) * width].reshape(n, width)
            if spec.kind == "tensor":
                dtype = np.dtype(spec.dtype).newbyteorder("<")
                out[name] = raw.view(dtype).astype(spec.dtype).reshape(n, *shape)
            else:
                count = int(np.prod(shape))
                bits = np.unpackbits(raw, axis=1, count=count, bitorder="little")
                out[name] = bits.view(bool).reshape(n, *shape)
        elif spec.kind == "vector":
            size = column.type.list_size
            # .values + slice, not .flatten(): flatten is ~100x slower on bool lists.
            flat = column.values.slice(column.offset * size, n * size).to_numpy(
                zero_copy_only=False
            )
            out[name] = flat.astype(spec.dtype).reshape(n, *shape)
        elif spec.kind == "scalar":
            out[name] = column.to_numpy(zero_copy_only=False)
        else:
            out[name] = column.to_pylist()
    return out
