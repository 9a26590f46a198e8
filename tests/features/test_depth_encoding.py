"""Depth image encoding options and depth tokens: same values, readable by common tools."""

from __future__ import annotations

import dataclasses
import io

import cv2
import numpy as np
import pytest
from PIL import Image

from nova_data.errors import ConfigError
from nova_data.features.depth import (
    PNG_FILTERS,
    DepthConfig,
    complete_depth,
    depth_png16,
    depth_tokens,
)
from nova_data.records import RecordConfig


@pytest.fixture(scope="module")
def dense():
    """A depth-like (180, 320) float32 image: smooth ground, a box, gaps of no depth."""
    rows = np.linspace(3.0, 60.0, 180, dtype=np.float32)[::-1, None]
    depth = np.repeat(rows, 320, axis=1) + np.linspace(0, 2, 320, dtype=np.float32)
    depth[60:120, 100:160] = 12.34
    depth[:, 250:260] = 0.0
    depth[::7] = 0.0
    return depth


@pytest.mark.parametrize("png_filter", sorted(PNG_FILTERS))
def test_every_png_filter_decodes_to_the_kitti_values_with_opencv_and_pil(dense, png_filter):
    data = depth_png16(dense, png_filter)
    want = np.clip(np.rint(dense.astype(np.float64) * 256), 0, 65535).astype(np.uint16)
    assert np.array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), want)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(data))).astype(np.uint16), want)


def test_the_filters_write_different_bytes_and_the_default_is_up(dense):
    assert depth_png16(dense, "up") != depth_png16(dense, "adaptive")
    assert DepthConfig().png_filter == "up" and depth_png16(dense) == depth_png16(dense, "up")
    declared = next(f for f in dataclasses.fields(DepthConfig) if f.name == "png_filter")
    assert set(declared.metadata["choices"]) == set(PNG_FILTERS)


def test_an_unknown_png_filter_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"record\.depth\.png_filter: 'paeth' is not one of"):
        RecordConfig(depth=DepthConfig(png_filter="paeth"))


def test_a_config_written_before_the_option_reads_as_adaptive():
    old = RecordConfig().to_dict()
    del old["depth"]["png_filter"]
    assert RecordConfig.from_dict(old).depth.png_filter == "adaptive"
    assert RecordConfig.from_dict(RecordConfig().to_dict()) == RecordConfig()


@pytest.mark.parametrize("shape, grid", [((720, 1280), 16), ((181, 317), 16), ((64, 48), 5)])
def test_depth_tokens_are_the_exact_patch_means_rounded_to_float32(shape, grid):
    rng = np.random.default_rng(shape[0])
    valid = rng.random(shape) < 0.6
    dense = np.where(valid, rng.uniform(0.5, 80.0, shape), 0.0).astype(np.float32)
    tokens, coverage = depth_tokens(dense, valid, grid)
    rows = np.linspace(0, shape[0], grid + 1).round().astype(int)
    cols = np.linspace(0, shape[1], grid + 1).round().astype(int)
    for i in range(grid):
        for j in range(grid):
            cell = (slice(rows[i], rows[i + 1]), slice(cols[j], cols[j + 1]))
            kept = dense[cell][valid[cell]].astype(np.longdouble)
            mean = kept.sum() / len(kept) if len(kept) else 0.0
            assert tokens[i, j] == np.float32(mean), (i, j)
            assert coverage[i, j] == np.float32(valid[cell].mean())
    # Pixels outside ``valid`` never count, whatever depth they hold.
    noisy = np.where(valid, dense, np.float32(99.0))
    assert np.array_equal(depth_tokens(noisy, valid, grid)[0], tokens)


def test_completion_keeps_returns_exactly_and_coverage_is_where_depth_is():
    rng = np.random.default_rng(7)
    sparse = np.zeros((720, 1280), np.float32)
    rows = np.arange(200, 720, 23)  # LiDAR-like rings, with jittered returns along each
    for r in rows:
        cols = np.sort(rng.choice(1280, 400, replace=False))
        sparse[r, cols] = rng.uniform(0.5, 120.0, cols.size).astype(np.float32)
    cfg = DepthConfig()
    dense, valid = complete_depth(sparse, cfg)
    returns = sparse > 0
    assert np.array_equal(dense[returns], np.minimum(sparse[returns], cfg.max_depth_m))
    assert valid[returns].all() and np.array_equal(valid, dense > 0)
    assert valid.sum() > 10 * returns.sum()  # the ring gaps are filled, not just the returns
    assert not valid[:150].any()  # nothing invented above the highest ring
