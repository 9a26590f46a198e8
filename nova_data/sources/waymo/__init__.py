"""Waymo Open Dataset source: v2 Parquet components and v1 TFRecord maps, no TensorFlow."""
