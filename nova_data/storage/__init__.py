"""Where outputs live: the dataset root (a local folder or a URI), the cache folder,
build locks, path confinement and done markers."""
