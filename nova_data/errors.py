"""One exception hierarchy for the whole toolkit.

Every message names what went wrong *and where*: the file, token, log or timestamp.
Callers that want to continue past a bad scene catch :class:`NovaDataError` (or one of
its subclasses) and report it; nothing in the library swallows an exception silently.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "GeometryError",
    "NovaDataError",
    "SchemaError",
    "ShardError",
    "SourceError",
]


class NovaDataError(Exception):
    """Base class of every error raised by nova-data."""


class SourceError(NovaDataError):
    """A source log (file, table, token) is missing, truncated or inconsistent."""


class SchemaError(NovaDataError):
    """A record or table violates the record contract (``schemas/``).

    Attributes:
        violations: every violation found, each ``"<field>: <problem>"``.
    """

    def __init__(self, message: str, violations: list[str] | None = None) -> None:
        self.violations = list(violations or [])
        if self.violations:
            message = message + "\n  " + "\n  ".join(self.violations)
        super().__init__(message)


class ShardError(NovaDataError):
    """A shard or manifest is missing, corrupt or does not match the manifest."""


class ConfigError(NovaDataError):
    """A configuration value is invalid or inconsistent."""


class GeometryError(NovaDataError, ValueError):
    """Geometry input is invalid: wrong shape, non-finite values, zero-norm quaternion."""
