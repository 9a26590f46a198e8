"""Readers of the Argoverse 2 Sensor dataset's on-disk layout (shared/reference/
av2-sensor-format.md; the ``av2`` package is the oracle the tests hold them to):
:mod:`~nova_data.sources.av2.layout` (logs, splits, cities, sensor files),
:mod:`~nova_data.sources.av2.tables` (poses, calibration, intrinsics, cuboids),
:mod:`~nova_data.sources.av2.lidar` (sweeps) and :mod:`~nova_data.sources.av2.vector_map`
(the log's map archive as layers and vector elements)."""
