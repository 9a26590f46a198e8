"""Oriented plane boxes: the corner order the scorers' front edge relies on, and the
overlap test broadcast over leading dimensions, touching included."""

from __future__ import annotations

import math

import numpy as np

from nova_data.geometry.boxes import box_corners, corners_overlap


def test_corners_start_front_left_and_turn_with_the_box():
    c = box_corners(np.array([1.0, 2.0, 0.0, 4.0, 2.0]))
    np.testing.assert_allclose(c, [[3, 3], [-1, 3], [-1, 1], [3, 1]])
    turned = box_corners(np.array([0.0, 0.0, math.pi / 2, 4.0, 2.0]))
    np.testing.assert_allclose(turned[0], [-1.0, 2.0], atol=1e-12)  # front-left: ahead, left
    assert box_corners(np.tile([0.0, 0.0, 0.0, 1.0, 1.0], (3, 7, 1))).shape == (3, 7, 4, 2)


def test_overlap_broadcasts_and_counts_touching():
    a = box_corners(np.array([0.0, 0.0, 0.0, 2.0, 2.0]))
    others = box_corners(
        np.array(
            [
                [2.0, 0.0, 0.0, 2.0, 2.0],  # edge to edge: touching
                [2.5, 0.0, 0.0, 2.0, 2.0],  # a gap of 0.5 m
                [2.3, 0.0, math.pi / 4, 2.0, 2.0],  # a corner into a's side
            ]
        )
    )
    assert corners_overlap(a[None], others).tolist() == [True, False, True]
    grid = np.broadcast_to(others, (4, 3, 4, 2))
    assert corners_overlap(a, grid).shape == (4, 3)
