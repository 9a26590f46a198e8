"""The package's version: what records, manifests and caches name as the converter's."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__ = version("nova-data")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"
