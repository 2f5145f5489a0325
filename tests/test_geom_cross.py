"""`shipcad.geom.cross3` is numpy's cross product of two 3-vectors, bit for bit: the
validation and the repair's frames use it in place of `np.cross` (a third of validating
the 30 x 30 grid), and their warnings, snaps and the BREP must not move."""
from __future__ import annotations

import numpy as np

from shipcad.geom import cross3, local_frame, off_plane_distance, polygon_area


def test_cross3_is_numpy_s_cross_bit_for_bit():
    rng = np.random.default_rng(7)
    for _ in range(20000):
        a = rng.normal(size=3) * 10.0 ** rng.integers(-6, 7)
        b = rng.normal(size=3) * 10.0 ** rng.integers(-6, 7)
        got, want = cross3(a, b), np.cross(a, b)
        assert got.dtype == want.dtype and np.array_equal(got, want)
    whole = cross3(np.array([1, 2, 3]), np.array([4, 5, 7]))
    assert whole.dtype == np.cross([1, 2, 3], [4, 5, 7]).dtype and whole.tolist() == [-1, 5, -3]


def test_the_plate_frames_are_those_of_numpy_s_cross():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        corners = rng.normal(size=(4, 3)) * 1000.0
        origin, u, v, normal = local_frame(corners)
        want_normal = np.cross(u, corners[-1] - origin)
        want_normal = want_normal / np.linalg.norm(want_normal)
        assert np.array_equal(normal, want_normal) and np.array_equal(v, np.cross(want_normal, u))
        n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
        assert off_plane_distance(corners) == float(abs(np.dot(corners[3] - corners[0], n / np.linalg.norm(n))))
        total = np.cross(corners[1] - corners[0], corners[2] - corners[0])
        assert polygon_area(corners[:3]) == float(np.linalg.norm(total) / 2)
