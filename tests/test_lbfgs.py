"""Several independent minimisations through the same numpy calls (`mesher.lbfgs`), and
the faces' relocation built on it: a problem's result is the same bits alone or beside
others, and is the minimum."""
from __future__ import annotations

import numpy as np
import pytest

from mesher import lbfgs
from mesher.relocate import FaceMesh, relocate_faces

from test_relocate import TRAPEZOID, _grid

STOP = lbfgs.Stopping(iterations=500, plateau_iterations=25, plateau_drop=1e-12)


def _separable(kinds: list[str]):
    """An energy over problems of `kinds` laid end to end: "bowl" (a stretched quadratic
    with its minimum at 1, 2, 3, ...) or "rosenbrock" (its minimum at 1, 1, ...)."""
    def one(kind: str, x: np.ndarray):
        if kind == "bowl":
            scale = np.arange(1, len(x) + 1, dtype=float) ** 2
            target = np.arange(1, len(x) + 1, dtype=float)
            return float(np.sum(scale * (x - target) ** 2)), 2 * scale * (x - target)
        a, b = x[:-1], x[1:]
        value = float(np.sum(100 * (b - a * a) ** 2 + (1 - a) ** 2))
        grad = np.zeros_like(x)
        grad[:-1] += -400 * a * (b - a * a) - 2 * (1 - a)
        grad[1:] += 200 * (b - a * a)
        return value, grad

    def energy(x: np.ndarray, problems: np.ndarray):
        values, grads, start = [], [], 0
        for k in problems:
            kind, size = kinds[k]
            v, g = one(kind, x[start : start + size])
            values.append(v)
            grads.append(g)
            start += size
        return np.array(values), np.concatenate(grads)

    return energy


def test_each_problem_reaches_its_own_minimum():
    kinds = [("bowl", 5), ("rosenbrock", 2), ("bowl", 1), ("rosenbrock", 6)]
    starts = [np.zeros(5), np.array([-1.2, 1.0]), np.array([10.0]), np.full(6, -0.5)]
    found = lbfgs.minimise(_separable(kinds), starts, np.array([1.0, 0.5, 1.0, 0.5]), STOP)
    assert np.allclose(found[0], np.arange(1, 6), atol=1e-6)
    assert np.allclose(found[1], 1.0, atol=1e-4)
    assert np.allclose(found[2], 1.0, atol=1e-6)
    assert np.allclose(found[3], 1.0, atol=1e-4)


def test_a_problem_gives_the_same_bits_alone_and_beside_others():
    """The easy problems finish early, so the hard one is worked on alone for most of its
    steps (the finished ones are no longer worked out): its bits must not move."""
    kinds = [("bowl", 3), ("rosenbrock", 4), ("bowl", 2), ("bowl", 7)]
    starts = [np.array([4.0, -2.0, 0.5]), np.array([-1.0, 0.8, 1.5, -0.3]), np.array([0.0, 0.0]), np.ones(7)]
    moves = np.array([0.3, 0.2, 1.0, 0.7])
    together = lbfgs.minimise(_separable(kinds), starts, moves, STOP)
    for k in range(len(kinds)):
        alone = lbfgs.minimise(_separable([kinds[k]]), [starts[k]], moves[k : k + 1], STOP)[0]
        assert alone.tobytes() == together[k].tobytes()


def test_the_first_step_moves_no_coordinate_further_than_asked():
    seen = []

    def energy(x, problems):
        seen.append(x.copy())
        return np.array([float(np.sum((x - 100.0) ** 2))]), 2 * (x - 100.0)

    lbfgs.minimise(energy, [np.zeros(3)], np.array([0.25]), lbfgs.Stopping(1, 25, 1e-4))
    assert np.abs(seen[1] - seen[0]).max() == pytest.approx(0.25)


def test_a_problem_that_cannot_go_lower_keeps_its_start():
    """At a minimum already (its gradient zero) the problem stops where it began."""
    kinds = [("bowl", 3)]
    start = np.array([1.0, 2.0, 3.0])
    assert lbfgs.minimise(_separable(kinds), [start], np.array([1.0]), STOP)[0].tobytes() == start.tobytes()


def test_every_problem_needs_a_coordinate():
    with pytest.raises(ValueError):
        lbfgs.minimise(_separable([("bowl", 1)]), [np.zeros(0)], np.array([1.0]), STOP)


def test_faces_relocated_together_move_as_each_would_alone():
    """A face's new places depend on its own mesh alone: the same bits whichever faces are
    relocated in the same call (a face group's child relocates its faces together)."""
    faces = []
    for corners, n, m in ((TRAPEZOID, 20, 10), (TRAPEZOID * [0.5, 1.0], 8, 12),
                          (np.array([[0.0, 0.0], [600.0, 0.0], [600.0, 400.0], [0.0, 400.0]]), 6, 4),
                          (np.array([[0.0, 0.0], [900.0, 100.0], [700.0, 600.0], [200.0, 450.0]]), 15, 9)):
        xyz, quads, inner = _grid(corners, n, m)
        faces.append(FaceMesh(xyz, quads, np.zeros((0, 3), dtype=np.int64), inner))
    together = relocate_faces(faces)
    assert together[2] is None  # the square grid: nothing to gain
    assert sum(t is not None for t in together) == 3
    for face, moved in zip(faces, together):
        alone = relocate_faces([face])[0]
        assert (alone is None) == (moved is None)
        if moved is not None:
            assert alone.tobytes() == moved.tobytes()
    # and in another order
    again = relocate_faces(faces[::-1])[::-1]
    assert all((a is None and b is None) or a.tobytes() == b.tobytes() for a, b in zip(again, together))


def test_a_face_whose_surface_cannot_be_found_keeps_its_mesh_and_the_others_move():
    """gmsh's side answers not-a-number where it cannot put a warped face's nodes back
    on its surface (`engines.gmsh.relocate`): that face is left as meshed, and the faces
    relocated with it move as they would alone."""
    def lift(x, y):
        return 2e-4 * x * y

    warped_xyz, warped_quads, warped_inner = _grid(TRAPEZOID, 20, 10, lift)
    warped = FaceMesh(warped_xyz, warped_quads, np.zeros((0, 3), dtype=np.int64), warped_inner,
                      lambda points: np.full_like(points, np.nan))
    xyz, quads, inner = _grid(TRAPEZOID, 20, 10)
    flat = FaceMesh(xyz, quads, np.zeros((0, 3), dtype=np.int64), inner)
    moved = relocate_faces([warped, flat])
    assert moved[0] is None
    assert moved[1] is not None and moved[1].tobytes() == relocate_faces([flat])[0].tobytes()
