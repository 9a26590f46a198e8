"""The registered sources: what ``build-shards --source NAME`` reads.

One line per source: its name and the ``module:attribute`` of its
:class:`~nova_data.sources.protocol.SourceSpec`, imported only when that source is used
(a nuScenes build never imports the synthetic town). Adding a source is a package of its
own with a spec, and one line here.
"""

from __future__ import annotations

import importlib
from functools import cache

from nova_data.errors import ConfigError
from nova_data.sources.protocol import SourceSpec

__all__ = ["SOURCES", "source_names", "source_spec"]

SOURCES = {
    "nuscenes": "nova_data.sources.nuscenes.spec:SPEC",
    "waymo": "nova_data.sources.waymo.spec:SPEC",
    "waymo-e2e": "nova_data.sources.waymo_e2e.spec:SPEC",
    "av2": "nova_data.sources.av2.spec:SPEC",
    "py123d": "nova_data.sources.py123d.spec:SPEC",
    "town": "nova_data.town.source:SPEC",
}


def source_names() -> tuple[str, ...]:
    """The registered sources' names, in registration order."""
    return tuple(SOURCES)


@cache
def source_spec(name: str) -> SourceSpec:
    """The spec of the registered source ``name``; ConfigError for another name."""
    if name not in SOURCES:
        raise ConfigError(f"source: {name!r} is not one of {list(SOURCES)}")
    module, attribute = SOURCES[name].split(":")
    spec = getattr(importlib.import_module(module), attribute)
    if not isinstance(spec, SourceSpec) or spec.name != name:
        raise TypeError(f"{SOURCES[name]}: not the SourceSpec of {name!r}")
    return spec
