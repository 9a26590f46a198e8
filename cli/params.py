"""Click parameter types shared by the commands."""

from __future__ import annotations

import math

import click

__all__ = ["FiniteFloat", "FiniteFloatRange", "NonEmptyPath", "NonEmptyText"]


class _Finite:
    """Mixin for float types: refuse NaN and infinity after the base conversion."""

    def convert(self, value, param, ctx):
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return number


class FiniteFloatRange(_Finite, click.FloatRange):
    """A float range that also refuses NaN and infinity (which compare False to any bound,
    so a plain FloatRange lets them through)."""

    name = "finite float range"


class _FiniteFloat(_Finite, click.types.FloatParamType):
    name = "finite float"


class _NonEmptyText(click.types.StringParamType):
    name = "text"

    def convert(self, value, param, ctx):
        text = super().convert(value, param, ctx)
        if not text.strip():
            self.fail("must not be empty.", param, ctx)
        return text


FiniteFloat = _FiniteFloat()
NonEmptyText = _NonEmptyText()


class NonEmptyPath(click.Path):
    """click.Path that refuses an empty value (``Path("")`` is the current folder)."""

    def convert(self, value, param, ctx):
        if not str(value).strip():
            self.fail("must not be empty.", param, ctx)
        return super().convert(value, param, ctx)
