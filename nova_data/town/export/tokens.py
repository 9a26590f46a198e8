"""Deterministic 32-hex tokens (nuScenes style): md5 of a namespace and a key."""

from __future__ import annotations

import hashlib

__all__ = ["Tokens"]


class Tokens:
    """``Tokens(ns)("lane", lane_id)`` -> the same 32-hex token for the same inputs."""

    def __init__(self, namespace: str) -> None:
        self.namespace = namespace

    def __call__(self, *parts: object) -> str:
        text = "/".join([self.namespace, *map(str, parts)])
        return hashlib.md5(text.encode()).hexdigest()
