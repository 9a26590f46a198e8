"""Records seen in another goal mode than the one their shards were built in.

Every record of contract v3 holds the values of all four goal modes (the waypoint's
offsets and bearing, the command, the intent, the next turn and its distance), so one
build trains and scores any mode: :class:`GoalView` is a dataset transform that writes
``goal_prompt`` and ``goal_token_ids`` again in its mode (the built-in tokenizer of that
mode, :class:`nova_data.features.goals.GoalTokenizer`) and then hands the record on::

    ShardDataset(root, transform=GoalView("command", goal_k=8))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from nova_data.contract.manifest import Manifest
from nova_data.errors import ConfigError
from nova_data.features.goals import GOAL_COLUMNS, GOAL_MODES, GoalTokenizer, render_goal

__all__ = ["GoalView", "shards_goal_mode"]


def shards_goal_mode(manifest: Manifest) -> str:
    """The goal mode a dataset folder was built in (manifests before the option: waypoint)."""
    return manifest.goal_mode


class GoalView:
    """A dataset transform: the goal prompt and ids in ``mode``, written from the record's
    goal columns, then ``then`` (default :func:`nova_data.reading.dataset.to_tensors`; None: the
    record)."""

    def __init__(self, mode: str, *, goal_k: int, then="tensors") -> None:
        from nova_data.reading.dataset import to_tensors

        if mode not in GOAL_MODES:
            raise ConfigError(f"goal mode {mode!r} is not one of {GOAL_MODES}")
        self.mode, self.tokenizer = mode, GoalTokenizer(goal_k, mode)
        self.then = to_tensors if then == "tensors" else then

    def columns(self, available: Sequence[str]) -> list[str]:
        """What the model reads plus the goal columns; ConfigError for shards of a contract
        before v3, which lack them."""
        from nova_data.reading.tensors import tensor_columns

        missing = [c for c in GOAL_COLUMNS if c not in available]
        if missing:
            raise ConfigError(
                f"goal mode {self.mode}: these shards have no {', '.join(missing)} (record "
                "contract v3 added them); rebuild them, or train in the mode they were built in"
            )
        return [*tensor_columns(available), *GOAL_COLUMNS, "goal_prompt"]

    def __call__(self, rec: dict[str, Any]) -> Any:
        out = dict(rec)
        out["goal_prompt"] = render_goal(self.mode, rec)
        out["goal_token_ids"] = self.tokenizer.encode(out["goal_prompt"])
        return self.then(out) if self.then else out
