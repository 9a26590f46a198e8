"""The record contract: its field specs (``schemas/record.v<N>.json``), the Arrow schema and
codec, the validator, the dataset manifest (:mod:`nova_data.contract.manifest`) and the
value sets records use (:data:`LIGHT_STATES`)."""

from __future__ import annotations

from nova_data.contract.arrow import (
    METADATA_CONTRACT_KEY,
    METADATA_DIMS_KEY,
    METADATA_VERSION_KEY,
    arrow_schema,
    decode_value,
    encode_value,
    records_to_table,
    table_to_records,
)
from nova_data.contract.spec import (
    FIELD_KINDS,
    SCHEMA_VERSION,
    Contract,
    FieldSpec,
    contract_from_json,
    load_contract,
)
from nova_data.contract.validate import (
    check_record,
    dims_from_schema,
    validate_record,
    validate_table,
)

# The states of the light ahead (the records' light_ahead values), in the contract's order:
# what a model that classifies lights predicts.
LIGHT_STATES: tuple[str, ...] = tuple(load_contract().field("light_ahead").allowed)
# The classes of the vector-map elements (map_vec_class indexes them), contract v5.
MAP_VECTOR_CLASSES: tuple[str, ...] = tuple(load_contract(5).field("map_vec_class").allowed)

__all__ = [
    "FIELD_KINDS",
    "LIGHT_STATES",
    "MAP_VECTOR_CLASSES",
    "METADATA_CONTRACT_KEY",
    "METADATA_DIMS_KEY",
    "METADATA_VERSION_KEY",
    "SCHEMA_VERSION",
    "Contract",
    "FieldSpec",
    "arrow_schema",
    "check_record",
    "contract_from_json",
    "decode_value",
    "dims_from_schema",
    "encode_value",
    "load_contract",
    "records_to_table",
    "table_to_records",
    "validate_record",
    "validate_table",
]
