"""The research harness: the reference NovaDrive model (``drive.model``: training,
inference) and its scoring (``drive.scoring``: closed loop in the town, open loop on
shards, ablations). It imports the data library; the data library never imports it
(tests/test_import_seam.py)."""
