"""The town's world: its road network and map layers, routes, traffic, pedestrians and
the expert's recorded drives."""
