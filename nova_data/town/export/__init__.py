"""The town's drives written in real formats: nuScenes (tables, map expansion, CAN bus),
Waymo v2 Parquet and v1 TFRecords, and WOD-E2E shards."""
