"""Feature stages: pure functions from typed log objects to record fields."""
