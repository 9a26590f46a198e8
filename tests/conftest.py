"""Shared fixtures."""

from __future__ import annotations

import pytest

from nova_data.contract import Contract, load_contract


@pytest.fixture(scope="session")
def contract() -> Contract:
    return load_contract()
