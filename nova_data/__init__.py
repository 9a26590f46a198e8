"""nova-data: real driving logs to token-ready records for vision-language driving policies.

The core (geometry, contract, log objects) depends on numpy only; torch is imported
lazily by the dataset and model modules.
"""

from __future__ import annotations

from nova_data.errors import (
    ConfigError,
    GeometryError,
    NovaDataError,
    SchemaError,
    ShardError,
    SourceError,
)
from nova_data.version import __version__

_DATASET_NAMES = ("ShardDataset", "ShardIterableDataset", "collate", "to_tensors")


def __getattr__(name: str):
    """``from nova_data import ShardDataset``: torch is imported only when asked for."""
    if name in _DATASET_NAMES:
        from nova_data.reading import dataset

        return getattr(dataset, name)
    if name == "ShardMixture":
        from nova_data.reading.mixture import ShardMixture

        return ShardMixture
    raise AttributeError(f"module 'nova_data' has no attribute {name!r}")


__all__ = [
    "ConfigError",
    "GeometryError",
    "NovaDataError",
    "SchemaError",
    "ShardDataset",
    "ShardError",
    "ShardIterableDataset",
    "ShardMixture",
    "SourceError",
    "__version__",
    "collate",
    "to_tensors",
]
