"""Regenerate docs/record-format.md from schemas/ (run after changing the contract)."""

from __future__ import annotations

from pathlib import Path

from nova_data.contract import load_contract
from nova_data.contract.doc import render_markdown

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    target = ROOT / "docs" / "record-format.md"
    target.write_text(render_markdown(load_contract()), encoding="utf-8")
    print(f"wrote {target}")
