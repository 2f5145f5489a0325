"""The preparation's shortcuts make the same numbers, bit for bit, as the arrays' way they
replace (issue 10: the repair's kernel-free steps, on the 30 x 30 grid's critical path):
a web's few points put on it by Newton's method in Python floats, and the openings'
outlines from angles worked out once."""
from __future__ import annotations

import math

import numpy as np
import pytest

from shipcad.geom import opening_outline_2d
from shipcad.model import Opening
from shipcad.repair import webs


def _web(rng) -> np.ndarray:
    """A planar 4-corner web, skewed and tapered, somewhere in space."""
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    corners = corners * rng.uniform(50, 5000, size=2) + rng.normal(scale=0.2, size=(4, 2)) * 300
    frame = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    return corners[:, 0:1] * frame[0] + corners[:, 1:2] * frame[1] + rng.normal(size=3) * 1e4


@pytest.mark.parametrize("count", [1, 2, 4, webs.FEW_POINTS])
def test_a_few_points_on_a_web_by_python_floats_are_the_arrays_numbers(count, monkeypatch):
    rng = np.random.default_rng(count)
    cases = []
    for _ in range(150):
        c = _web(rng)
        s, t = rng.uniform(-0.2, 1.2, size=(2, count))  # inside, and a little past the edges
        points = ((1 - s) * (1 - t))[:, None] * c[0] + (s * (1 - t))[:, None] * c[1] \
            + (s * t)[:, None] * c[2] + ((1 - s) * t)[:, None] * c[3]
        cases.append((c, points))
    cases.append((cases[0][0], cases[0][0][[0, 2]]))  # corners themselves
    fast = [webs._web_parameters(c, p) for c, p in cases]
    monkeypatch.setattr(webs, "FEW_POINTS", 0)
    arrays = [webs._web_parameters(c, p) for c, p in cases]
    for got, want in zip(fast, arrays):
        assert got.shape == want.shape and got.dtype == want.dtype
        assert got.tobytes() == want.tobytes()


def test_a_degenerate_web_is_left_to_the_arrays(monkeypatch):
    """Two corners at one place: the iteration meets a zero determinant or a number that
    is not finite, the Python floats give up, and the arrays' way answers, as before."""
    c = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert webs._newton_few([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0]]) is None
    with np.errstate(all="ignore"):
        got = webs._web_parameters(c, np.array([[1.0, 0.0, 0.0]]))
        monkeypatch.setattr(webs, "FEW_POINTS", 0)
        want = webs._web_parameters(c, np.array([[1.0, 0.0, 0.0]]))
    assert got.tobytes() == want.tobytes()


def _outline_point_by_point(opening: Opening, samples_per_arc: int) -> np.ndarray:
    """The outline as it was drawn before the angles were kept: one point at a time."""
    a, b, r = opening.a, opening.b, opening.r
    pts = []
    centres = [(a / 2, -b / 2), (a / 2, b / 2), (-a / 2, b / 2), (-a / 2, -b / 2)]
    for k, (cx, cy) in enumerate(centres):
        for j in range(samples_per_arc + 1):
            ang = -math.pi / 2 + k * math.pi / 2 + j * (math.pi / 2) / samples_per_arc
            pts.append((cx + r * math.cos(ang), cy + r * math.sin(ang)))
    pts = np.array(pts)
    c, s = math.cos(math.radians(opening.phi)), math.sin(math.radians(opening.phi))
    return pts @ np.array([[c, -s], [s, c]]).T + np.array([opening.x, opening.y])


@pytest.mark.parametrize("samples", [16, 24, 64, 5])
def test_an_outline_from_the_kept_angles_is_the_one_drawn_point_by_point(samples):
    rng = np.random.default_rng(samples)
    for _ in range(200):
        a, b = rng.choice([0.0, 1.0], size=2) * rng.uniform(10, 2000, size=2)
        opening = Opening(x=float(rng.uniform(-5e3, 5e3)), y=float(rng.uniform(-5e3, 5e3)),
                          phi=float(rng.choice([0.0, 90.0, rng.uniform(0, 360)])), a=float(a), b=float(b),
                          r=float(rng.uniform(5, 600)))
        got = opening_outline_2d(opening, samples_per_arc=samples)
        assert got.tobytes() == _outline_point_by_point(opening, samples).tobytes()
    square = Opening(x=1.0, y=2.0, phi=30.0, a=400.0, b=300.0, r=0.0)
    assert opening_outline_2d(square).shape == (4, 2)
