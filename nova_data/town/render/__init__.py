"""What the town's sensors see: cameras, LiDAR, the ground texture, the Waymo rig, depth checks."""
