"""Closed-loop driving in the town: the environment scoring drives and its reference controllers."""
