"""nova-data: real driving logs to token-ready records for vision-language driving policies.

The core (geometry, contract, log objects) depends on numpy only; torch is imported
lazily by the dataset and model modules.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from nova_data.errors import (
    ConfigError,
    GeometryError,
    NovaDataError,
    SchemaError,
    ShardError,
    SourceError,
)

try:
    __version__ = version("nova-data")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"

__all__ = [
    "ConfigError",
    "GeometryError",
    "NovaDataError",
    "SchemaError",
    "ShardError",
    "SourceError",
    "__version__",
]
