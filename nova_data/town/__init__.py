"""Synthetic town: a procedural driving world that writes real-format nuScenes and Waymo logs."""
