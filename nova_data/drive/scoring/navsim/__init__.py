"""NAVSIM's scores on nova-data shards: PDMS and EPDMS of a plan, simulated and scored as
NAVSIM's one-stage scorer does (:mod:`~nova_data.drive.scoring.navsim.tracking` drives the
plan; docs/scoring.md says where ours differs and why)."""
