"""Reading shards: the PyTorch datasets, mixtures, augmentation, goal views, the shard
cache, dataset validation and contact sheets."""
