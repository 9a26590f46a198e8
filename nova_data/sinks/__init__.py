"""Sinks: write validated records to shards (Parquet, MCAP) atomically."""
