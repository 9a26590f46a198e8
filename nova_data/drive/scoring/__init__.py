"""Scoring: closed loop in the synthetic town and open loop on shards, with the paper's tables."""
