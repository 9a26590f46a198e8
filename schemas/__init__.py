"""Record contract data, installed as ``nova_data.schemas`` (JSON files only, no code)."""
