"""docs/record-format.md is generated from schemas/ and must not go stale."""

from __future__ import annotations

from nova_data.contract import load_contract
from nova_data.contract.doc import render_markdown
from tests.paths import REPO

DOC = REPO / "docs" / "record-format.md"


def test_record_format_doc_is_current():
    expected = render_markdown(load_contract())  # the newest contract
    assert DOC.read_text(encoding="utf-8") == expected, (
        "docs/record-format.md is stale: run `python tools/gen_record_doc.py`"
    )


def test_doc_lists_every_field():
    contract = load_contract()
    text = render_markdown(contract)
    for name in contract.names:
        assert f"| `{name}` |" in text
