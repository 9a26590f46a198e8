"""Reader of py123d's unified log format (Arrow IPC files with msgpack metadata; the
format's facts: shared/reference/py123d-format.md, py123d's own code is the authority):
:mod:`~nova_data.sources.py123d.arrow` (files, metadata, numpy values),
:mod:`~nova_data.sources.py123d.layout` (logs, splits, maps),
:mod:`~nova_data.sources.py123d.map` (a map file as a VectorMap) and
:mod:`~nova_data.sources.py123d.source` (logs as scenes)."""
