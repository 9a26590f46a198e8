"""nuScenes source: tables, map expansion and CAN bus read without the devkit."""
