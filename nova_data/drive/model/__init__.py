"""NovaDrive-small: the reference goal-conditioned driving model trained on nova-data shards."""
