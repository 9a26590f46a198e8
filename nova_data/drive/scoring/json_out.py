"""Score files as strict JSON: never NaN or Infinity, which JSON has no number for."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from nova_data.errors import NovaDataError

__all__ = ["write_scores"]


def _first_non_finite(value: Any, key: str) -> str | None:
    """The key path of the first float in ``value`` that is not finite, or None."""
    if isinstance(value, float) and not math.isfinite(value):
        return key
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return None
    for k, v in items:
        found = _first_non_finite(v, f"{key}.{k}" if key else str(k))
        if found is not None:
            return found
    return None


def write_scores(path: Path, scores: Any) -> None:
    """``scores`` as indented JSON at ``path``; a NovaDataError naming the key of a value
    that is not finite (nothing is written then)."""
    bad = _first_non_finite(scores, "")
    if bad is not None:
        raise NovaDataError(f"{path}: {bad} is not a finite number; the scores are not written")
    Path(path).write_text(json.dumps(scores, indent=1, allow_nan=False))
