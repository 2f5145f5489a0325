"""Moving a face's inner nodes so that its quads' corners come near 90 degrees.

A free (unstructured) mesher spreads the skew of a face's outline over all its quads:
on a trapezoid every quad leans a little, by 10-30 degrees, and none is within the
80-100 degree band a surveyor asks for. The same elements, with the same connections,
can keep most corners near square and gather the lean into a few elements along the
outline. This module finds such positions for one face's inner nodes, engine-free: the
face's nodes and elements in, new positions of the inner nodes out, or None where they
would not be better. The face's boundary nodes (shared with its neighbours, the
stiffeners' beams and the load points) never move, so the mesh stays conforming.

The positions minimise, over the face's best-fit plane (a warped face's nodes are
put back on its surface by the engine's `project`):
- per quad corner, a robust penalty of its departure from 90 degrees (a Welsch term,
  which stops paying for a corner once it is far off, so the lean gathers where it
  must) plus a small square term (the worst corner still counts, as eta does), and a
  steep one beyond 35 degrees (the rules' 45-135 band);
- per triangle corner, a steep penalty outside 35-110 degrees and a weak pull towards
  60 (without it the triangles beside squarer quads turned half-square: W1's median
  smallest triangle angle 41.0 -> 36.6 degrees; with it 38.2, the quads' gain the same);
- per element, a steep penalty on any two of its edges whose lengths differ by more
  than ASPECT_LIMIT times, and a weak pull of every edge towards the face's typical
  length;
- a barrier against any corner closing below 5 degrees (no element can fold).
An element the new places would make break a rule it did not break (an irregular
element of the seed paper's delta, a quad outside 45-135 degrees) gets its nodes back
(`_keep_rules`). Of the places as found and those with nodes put back, the better one
is kept if the face then has no more irregular elements and no more elements breaking
a rule than before, and gains in quads within 80-100 degrees plus summed eta
(`_better_of`); else the face stays as it was."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from metrics.quality import aspect_ratio, is_folded, quad_angles, quad_eta, tria_angles

WELSCH_SCALE_DEG = 12.0
"""Corners further than this from 90 degrees weigh little more than a corner twice as far."""
SQUARE_WEIGHT = 0.1
STEEP_BEYOND_DEG = 35.0
ASPECT_LIMIT = 2.5
ASPECT_WEIGHT = 20.0
LENGTH_WEIGHT = 0.05
TRIANGLE_BAND_DEG = (35.0, 110.0)
TRIANGLE_WEIGHT = 1.0
"""A triangle corner's square pull towards 60 degrees."""
MAX_ITERATIONS = 200
PLATEAU_ITERATIONS = 25
PLATEAU_DROP = 1e-4
"""L-BFGS stops once the last PLATEAU_ITERATIONS steps lowered the energy by less than
this share of it."""
PLANAR = 1e-7
"""A face whose nodes lie this close (relative to its size) to their best-fit plane is planar."""

Project = Callable[[np.ndarray], np.ndarray]


def relocate_face(xyz: np.ndarray, quads: np.ndarray, trias: np.ndarray, inner: np.ndarray,
                  project: Project | None = None) -> np.ndarray | None:
    """New positions for the nodes `inner` (a boolean mask over `xyz`'s rows) of a face
    meshed with `quads` and `trias` (rows of `xyz`), or None where the face's mesh would
    not be better. `project(points)`: the nearest points on the face's surface, called
    for a face that is not planar (without it such a face is left alone)."""
    return relocate_faces([FaceMesh(xyz, quads, trias, inner, project)])[0]


@dataclass
class FaceMesh:
    """One face's mesh as `relocate_faces` takes it."""

    xyz: np.ndarray
    quads: np.ndarray
    """(q, 4) rows of `xyz`."""
    trias: np.ndarray
    inner: np.ndarray
    """Boolean mask over `xyz`: the nodes inside the face, free to move."""
    project: Project | None = None
    """The nearest points on the face's surface (needed where the face is not planar)."""


def relocate_faces(faces: list[FaceMesh]) -> list[np.ndarray | None]:
    """`relocate_face` for each of `faces`, each minimised on its own: a face's new places
    depend on its mesh alone. (One minimisation over a group's faces together saved a
    third of the time but, its steps shared, lost quality: G1 xi 94.48 -> 94.22.)"""
    out = []
    for face in faces:
        p = _prepare(face)
        if p is None:
            out.append(None)
            continue
        problem = _Energy(p.flat, p.movable, p.quads, p.trias, p.quad_sign, p.tria_sign, p.typical)
        solved = _minimise(problem, p.flat[p.movable].ravel(), 0.1 * p.typical, MAX_ITERATIONS)
        out.append(_finish(face, p, solved.reshape(-1, 2)))
    return out


@dataclass
class _Prepared:
    quads: np.ndarray
    trias: np.ndarray
    movable: np.ndarray
    centre: np.ndarray
    axes: np.ndarray
    planar: bool
    flat: np.ndarray
    quad_sign: np.ndarray
    tria_sign: np.ndarray
    typical: float


def _prepare(face: FaceMesh) -> _Prepared | None:
    """The face in its best-fit plane, or None where it is not to be moved."""
    xyz = face.xyz
    quads = np.asarray(face.quads, dtype=np.int64).reshape(-1, 4)
    trias = np.asarray(face.trias, dtype=np.int64).reshape(-1, 3)
    movable = np.flatnonzero(face.inner)
    if len(movable) == 0 or len(quads) == 0 or _nothing_to_gain(xyz, quads, trias):
        return None
    centre = xyz.mean(axis=0)
    _, spread, axes = np.linalg.svd(xyz - centre, full_matrices=False)
    planar = bool(spread[2] <= PLANAR * spread[0])
    if not planar and face.project is None:
        return None
    flat = (xyz - centre) @ axes[:2].T
    quad_sign = _orientation(flat, quads)
    tria_sign = _orientation(flat, trias)
    if quad_sign is None or tria_sign is None:
        return None  # the face folds over in its plane: too warped to move in it
    edges = np.roll(flat[quads], -1, axis=1) - flat[quads]
    typical = float(np.median(np.linalg.norm(edges, axis=2)))
    return _Prepared(quads, trias, movable, centre, axes, planar, flat, quad_sign, tria_sign, typical)


def _finish(face: FaceMesh, p: _Prepared, moved_flat: np.ndarray) -> np.ndarray | None:
    """The movable nodes' new places in space, checked (`_keep_rules`, `_better_of`)."""
    xyz = face.xyz
    normal_offset = ((xyz[p.movable] - p.centre) @ p.axes[2])[:, None] * p.axes[2]
    moved = p.centre + moved_flat @ p.axes[:2] + normal_offset
    if not p.planar:
        moved = np.asarray(face.project(moved), dtype=float).reshape(-1, 3)
    if not np.all(np.isfinite(moved)):
        return None
    after = xyz.copy()
    after[p.movable] = moved
    chosen = _better_of(xyz, [after, _keep_rules(xyz, after, p.movable, p.quads, p.trias)], p.quads, p.trias)
    return None if chosen is None else chosen[p.movable]


def _minimise(energy, x: np.ndarray, first_move: float, iterations: int,
              memory: int = 8) -> np.ndarray:
    """Limited-memory BFGS with a backtracking line search, in plain numpy (scipy's
    Fortran L-BFGS-B spent most of its time in threaded BLAS calls on vectors of a few
    hundred entries: 1.6 s against 0.24 s single-threaded on one W1 face). The first
    step moves no node more than `first_move`. Stops when a step no longer lowers the
    energy by a relative 1e-9, three times running, or when the last PLATEAU_ITERATIONS
    steps together lowered it by less than PLATEAU_DROP of it."""
    value, grad = energy(x)
    history: list[tuple[np.ndarray, np.ndarray, float, float, float]] = []  # s, y, 1 / sy, sy, yy
    stalled = 0
    values = [value]
    for _ in range(iterations):
        direction = -_two_loop(grad, history)
        slope = _dot(grad, direction)
        if slope >= 0.0:
            history.clear()
            direction, slope = -grad, -_dot(grad, grad)
        if slope == 0.0:
            break
        step = 1.0 if history else first_move / max(float(np.abs(direction).max()), 1e-300)
        while True:
            trial = x + step * direction
            trial_value, trial_grad = energy(trial)
            if np.isfinite(trial_value) and trial_value <= value + 1e-4 * step * slope:
                break
            step *= 0.5
            if step * float(np.abs(direction).max()) < 1e-9 * first_move:
                return x
        s, y = trial - x, trial_grad - grad
        sy, yy = _dot(s, y), _dot(y, y)
        if sy > 1e-12 * float(np.sqrt(_dot(s, s) * yy)):
            history.append((s, y, 1.0 / sy, sy, yy))
            if len(history) > memory:
                history.pop(0)
        stalled = stalled + 1 if value - trial_value <= 1e-9 * max(abs(value), 1.0) else 0
        x, value, grad = trial, trial_value, trial_grad
        values.append(value)
        if stalled >= 3 or (len(values) > PLATEAU_ITERATIONS
                            and values[-1 - PLATEAU_ITERATIONS] - value <= PLATEAU_DROP * abs(value)):
            break
    return x


def _two_loop(grad: np.ndarray, history) -> np.ndarray:
    """The inverse Hessian estimate of L-BFGS applied to `grad`."""
    q = grad.copy()
    alphas = []
    for s, y, rho, _, _ in reversed(history):
        a = rho * _dot(s, q)
        q -= a * y
        alphas.append(a)
    if history:
        _, _, _, sy, yy = history[-1]
        q *= sy / yy
    for (s, y, rho, _, _), a in zip(history, reversed(alphas)):
        b = rho * _dot(y, q)
        q += (a - b) * s
    return q


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """a . b summed by numpy's pairwise sum: the same bits whatever BLAS and its threads.
    `np.add.reduce` is what `np.sum` calls, without its Python wrapping (80,000 calls on
    W1: a quarter of the relocation's time went to the wrapping)."""
    return float(_sum(a * b))


def _sum(a: np.ndarray) -> float:
    """`np.sum(a)`, the same bits, without its Python wrapping."""
    return _add_reduce(a, axis=None)


_add_reduce = np.add.reduce


def _nothing_to_gain(xyz, quads, trias) -> bool:
    """Every quad already within 80-100 degrees and no triangle."""
    if len(trias):
        return False
    dev = np.abs(np.degrees(quad_angles(xyz, quads)) - 90.0)
    return bool(np.all(dev <= 10.0))


def _orientation(flat: np.ndarray, elems: np.ndarray) -> np.ndarray | None:
    """+1 / -1 per element: its turn in the plane; None if any element has corners
    turning both ways (folded in this plane)."""
    if len(elems) == 0:
        return np.zeros(0)
    turn = _signed_angles(flat, elems)
    positive = np.all(turn > 0, axis=1)
    negative = np.all(turn < 0, axis=1)
    if not np.all(positive | negative):
        return None
    return np.where(positive, 1.0, -1.0)


def _signed_angles(flat: np.ndarray, elems: np.ndarray) -> np.ndarray:
    """Each corner's angle between the edge to the next corner and the edge to the
    previous one, signed by the turn."""
    corner = flat[elems]
    to_next = np.roll(corner, -1, axis=1) - corner
    to_prev = np.roll(corner, 1, axis=1) - corner
    cross = to_next[..., 0] * to_prev[..., 1] - to_next[..., 1] * to_prev[..., 0]
    dot = (to_next * to_prev).sum(axis=-1)
    return np.arctan2(cross, dot)


class _Energy:
    """The function L-BFGS minimises, and its gradient, over the movable nodes' plane
    coordinates. Every corner of every element is one row: its node, the next and the
    previous corner's nodes (the edge to the next corner is the element's edge), and the
    element's turn; the quads' rows come first, four per quad, then the triangles'."""

    def __init__(self, flat, movable, quads, trias, quad_sign, tria_sign, typical: float):
        """`typical`: the face's typical edge length."""
        self.movable = movable
        # the plane coordinates one array each: the arithmetic below is the same, element
        # for element, as on (n, 2) rows, without strided columns and their views
        self.flat_x, self.flat_y = flat[:, 0].copy(), flat[:, 1].copy()
        self.typical, self.log_typical = typical, float(np.log(typical))
        self.n_quad_corners = 4 * len(quads)
        self.node = np.concatenate([quads.ravel(), trias.ravel()])
        self.next = np.concatenate([np.roll(quads, -1, axis=1).ravel(), np.roll(trias, -1, axis=1).ravel()])
        self.prev = np.concatenate([np.roll(quads, 1, axis=1).ravel(), np.roll(trias, 1, axis=1).ravel()])
        self.sign = np.concatenate([np.repeat(quad_sign, 4), np.repeat(tria_sign, 3)])
        self.scatter = np.concatenate([self.next, self.prev, self.node])
        self.n = len(flat)

    def __call__(self, x: np.ndarray):
        px, py = self.flat_x.copy(), self.flat_y.copy()
        px[self.movable], py[self.movable] = x[0::2], x[1::2]
        cx, cy = px[self.node], py[self.node]
        nx, ny = px[self.next] - cx, py[self.next] - cy  # the edge to the next corner
        qx, qy = px[self.prev] - cx, py[self.prev] - cy  # the edge to the previous one
        cross = nx * qy - ny * qx
        dot = nx * qx + ny * qy
        angle = np.arctan2(cross, dot) * self.sign
        q = self.n_quad_corners
        penalty, slope = np.empty_like(angle), np.empty_like(angle)
        penalty[:q], slope[:q] = _corner_penalty(angle[:q], True)
        penalty[q:], slope[q:] = _corner_penalty(angle[q:], False)
        closing = np.minimum(angle - _FIVE_DEGREES, 0.0)
        value = float(_sum(penalty + 100.0 * closing ** 2))
        slope = (slope + 200.0 * closing) * self.sign
        # d angle = (dot d cross - cross d dot) / (cross^2 + dot^2)
        norm2 = np.maximum(cross ** 2 + dot ** 2, 1e-300)
        by_cross, by_dot = slope * dot / norm2, -slope * cross / norm2
        length_value, edge_x, edge_y = self._lengths(nx, ny)
        next_x = by_cross * qy + by_dot * qx  # by the next corner, the previous one, the corner itself
        next_x += edge_x
        next_y = -by_cross * qx + by_dot * qy
        next_y += edge_y
        prev_x = -by_cross * ny + by_dot * nx
        prev_y = by_cross * nx + by_dot * ny
        grad_x = np.bincount(self.scatter, weights=np.concatenate([next_x, prev_x, -(next_x + prev_x)]),
                             minlength=self.n)
        grad_y = np.bincount(self.scatter, weights=np.concatenate([next_y, prev_y, -(next_y + prev_y)]),
                             minlength=self.n)
        grad = np.empty(2 * len(self.movable))
        grad[0::2], grad[1::2] = grad_x[self.movable], grad_y[self.movable]
        return value + length_value, grad

    def _lengths(self, edge_x: np.ndarray, edge_y: np.ndarray):
        """The edge-length terms and their gradient by each corner's edge to the next."""
        length = np.maximum(np.sqrt(edge_x ** 2 + edge_y ** 2), 1e-12 * self.typical)
        log_length = np.log(length)
        pull = log_length - self.log_typical
        value = LENGTH_WEIGHT * float(_sum(pull ** 2))
        by_log = 2.0 * LENGTH_WEIGHT * pull
        q = self.n_quad_corners
        for part, k in ((slice(0, q), 4), (slice(q, None), 3)):
            logs = log_length[part].reshape(-1, k)
            ratio = logs[:, :, None] - logs[:, None, :]  # every pair of the element's edges
            excess = np.sign(ratio) * np.maximum(np.abs(ratio) - np.log(ASPECT_LIMIT), 0.0)
            value += 0.5 * ASPECT_WEIGHT * float(_sum(excess ** 2))
            by_log[part] += 2.0 * ASPECT_WEIGHT * _add_reduce(excess, axis=2).ravel()
        scale = by_log / length ** 2
        return value, scale * edge_x, scale * edge_y


_FIVE_DEGREES = np.radians(5.0)


def _corner_penalty(angle: np.ndarray, is_quad: bool):
    """Penalty of each corner angle (radians) and its derivative."""
    if is_quad:
        dev = angle - np.pi / 2
        dev2 = dev ** 2
        welsch = dev2 + _WELSCH_SCALE2
        penalty = dev2 / welsch + SQUARE_WEIGHT * dev2
        slope = 2 * dev * _WELSCH_SCALE2 / welsch ** 2 + 2 * SQUARE_WEIGHT * dev
        steep = np.sign(dev) * np.maximum(np.abs(dev) - _STEEP_BEYOND, 0.0)
        return penalty + 50.0 * steep ** 2, slope + 100.0 * steep
    out = np.minimum(angle - _TRIANGLE_LOW, 0.0) + np.maximum(angle - _TRIANGLE_HIGH, 0.0)
    off = angle - np.pi / 3
    return 20.0 * out ** 2 + TRIANGLE_WEIGHT * off ** 2, 40.0 * out + 2.0 * TRIANGLE_WEIGHT * off


_WELSCH_SCALE2 = np.radians(WELSCH_SCALE_DEG) ** 2
_STEEP_BEYOND = np.radians(STEEP_BEYOND_DEG)
_TRIANGLE_LOW, _TRIANGLE_HIGH = np.radians(TRIANGLE_BAND_DEG)


def element_flags(xyz: np.ndarray, quads: np.ndarray, trias: np.ndarray) -> dict[str, np.ndarray]:
    """Per element, what `face_measures` counts: "in_band" (quads within 80-100 degrees),
    "eta" (quads), and over the quads then the triangles "irregular" (the seed paper's
    delta: a quad folded, of aspect ratio above 3 or with an angle below 10 or above 170
    degrees; a triangle of aspect ratio 5 or more, or with such an angle) and "broken"
    (irregular, or a quad outside 45-135 degrees)."""
    out = {"in_band": np.zeros(0, dtype=bool), "eta": np.zeros(0)}
    irregular, broken = [], []
    if len(quads):
        radians = quad_angles(xyz, quads)
        folded = is_folded(xyz, quads)
        angles = np.degrees(radians)
        dev = np.abs(angles - 90.0).max(axis=1)
        out["eta"] = quad_eta(xyz, quads, radians, folded)
        out["in_band"] = (dev <= 10.0) & ~folded
        bad = folded | (aspect_ratio(xyz, quads) > 3.0) | (dev > 80.0) | ~np.isfinite(dev)
        irregular.append(bad)
        broken.append(bad | (dev > 45.0))
    if len(trias):
        angles = np.degrees(tria_angles(xyz, trias))
        bad = ((aspect_ratio(xyz, trias) >= 5.0) | (angles.min(axis=1) < 10.0) | (angles.max(axis=1) > 170.0)
               | ~np.isfinite(angles).all(axis=1))
        irregular.append(bad)
        broken.append(bad)
    none = np.zeros(0, dtype=bool)
    out["irregular"] = np.concatenate(irregular) if irregular else none
    out["broken"] = np.concatenate(broken) if broken else none
    return out


def face_measures(xyz: np.ndarray, quads: np.ndarray, trias: np.ndarray) -> dict[str, float]:
    """What `_better_of` compares: quads within 80-100 degrees ("xi"), the quads' summed
    eta, the irregular elements and those breaking a rule (`element_flags`)."""
    flags = element_flags(xyz, quads, trias)
    return {"xi": float(np.count_nonzero(flags["in_band"])), "eta": float(np.sum(flags["eta"])),
            "irregular": float(np.count_nonzero(flags["irregular"])),
            "broken": float(np.count_nonzero(flags["broken"]))}


def _keep_rules(before_xyz: np.ndarray, after_xyz: np.ndarray, movable: np.ndarray, quads, trias,
                rounds: int = 3) -> np.ndarray:
    """`after_xyz` with the movable nodes of every element it made break a rule put back
    where they were, a few rounds (putting some back can break a neighbour)."""
    was_broken = element_flags(before_xyz, quads, trias)["broken"]
    elements = list(quads) + list(trias)
    for _ in range(rounds):
        newly = np.flatnonzero(element_flags(after_xyz, quads, trias)["broken"] & ~was_broken)
        if len(newly) == 0:
            break
        back = np.intersect1d(np.unique(np.concatenate([elements[i] for i in newly])), movable)
        after_xyz = after_xyz.copy()
        after_xyz[back] = before_xyz[back]
    return after_xyz


def _better_of(before_xyz: np.ndarray, candidates: list[np.ndarray], quads, trias) -> np.ndarray | None:
    """The best of `candidates` (the face's nodes moved) that has no more irregular
    elements and no more elements breaking a rule than the face had (counting elements,
    as delta does: one element set right pays for one newly broken) and gains in quads
    within 80-100 plus summed eta; the fewest broken first, then the largest gain. None
    if none does."""
    before = face_measures(before_xyz, quads, trias)
    best, best_key = None, None
    for candidate in candidates:
        after = face_measures(candidate, quads, trias)
        if (after["irregular"] > before["irregular"] or after["broken"] > before["broken"]
                or after["xi"] + after["eta"] <= before["xi"] + before["eta"] + 1e-9):
            continue
        key = (after["broken"], -(after["xi"] + after["eta"]))
        if best_key is None or key < best_key:
            best, best_key = candidate, key
    return best


def relocate_raw(raw, faces: list[int]) -> int:
    """Move, in `raw` (a `mesher.build.RawMesh`), the inner nodes of those of `faces` that
    are planar, for an engine that cannot put a node back on a warped surface (netgen's
    meshes come back as arrays, its OpenCASCADE stays in its worker). A face's inner nodes
    are those of its elements that no other face, beam, imprint line or load point uses
    and that lie on no edge its elements use once (its boundary). Returns how many faces
    moved."""
    wanted = set(faces)
    elements = {}  # face -> its (k, 4) and (k, 3) node id arrays
    for part in (raw.quads, raw.trias):
        for face, conn in part:
            elements.setdefault(face, []).append(np.asarray(conn, dtype=np.int64))
    users = [np.unique(np.concatenate([c.ravel() for c in parts])) for parts in elements.values()]
    ids, count = np.unique(np.concatenate(users) if users else np.zeros(0, dtype=np.int64), return_counts=True)
    fixed = [ids[count > 1], np.array(list(raw.points.values()), dtype=np.int64)]
    fixed += [np.asarray(conn, dtype=np.int64).ravel() for part in (raw.beams, raw.lines) for _, conn in part]
    fixed = np.concatenate(fixed)
    row_of = np.argsort(raw.node_ids, kind="stable")
    sorted_ids = raw.node_ids[row_of]
    moved = 0
    for face in sorted(wanted & set(elements)):
        quads, trias = (np.concatenate([np.zeros((0, k), dtype=np.int64)]
                                       + [c for c in elements[face] if c.shape[1] == k]) for k in (4, 3))
        nodes = np.unique(np.concatenate([quads.ravel(), trias.ravel()]))
        inner = ~np.isin(nodes, fixed) & ~np.isin(nodes, _boundary_nodes(quads, trias))
        rows = row_of[np.searchsorted(sorted_ids, nodes)]
        face_mesh = FaceMesh(raw.coords[rows], np.searchsorted(nodes, quads), np.searchsorted(nodes, trias), inner)
        new = relocate_faces([face_mesh])[0]
        if new is not None:
            raw.coords[rows[inner]] = new
            moved += 1
    return moved


def _boundary_nodes(quads: np.ndarray, trias: np.ndarray) -> np.ndarray:
    """The nodes on edges that only one of the elements uses."""
    edges = [np.stack([el, np.roll(el, -1, axis=1)], axis=-1).reshape(-1, 2) for el in (quads, trias) if len(el)]
    edges = np.sort(np.concatenate(edges), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    return np.unique(unique[count == 1])
