"""Logging set-up. The library only logs through ``logging.getLogger(__name__)``;
the CLI calls :func:`configure_logging` once."""

from __future__ import annotations

import logging

__all__ = ["LOG_LEVELS", "configure_logging"]

LOG_LEVELS = ("debug", "info", "warning", "error")


def configure_logging(level: str = "info") -> None:
    """Send nova-data's log records to stderr at ``level`` (one of :data:`LOG_LEVELS`)."""
    numeric = getattr(logging, level.upper())
    root = logging.getLogger("nova_data")
    root.setLevel(numeric)
    if not root.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)
    for handler in root.handlers:
        handler.setLevel(numeric)
