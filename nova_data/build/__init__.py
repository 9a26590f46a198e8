"""build-shards: a registered source's scenes -> validated records -> shards + manifest.

The parts: :mod:`~nova_data.build.config` (BuildConfig, each setting declared once),
:mod:`~nova_data.build.splits` (a scene's split, by log), :mod:`~nova_data.build.scene_job`
(one scene into its part, resumable), :mod:`~nova_data.build.packing` (parts into shards,
one sink per format), :mod:`~nova_data.build.manifest_content` (the manifest) and
:mod:`~nova_data.build.pipeline` (:func:`build_shards`, which runs them).
"""

from __future__ import annotations

from nova_data.build.config import BuildConfig, scene_list
from nova_data.build.pipeline import build_shards
from nova_data.build.results import BuildResult, SceneResult

__all__ = ["BuildConfig", "BuildResult", "SceneResult", "build_shards", "scene_list"]
