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
from . import lbfgs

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
STOPPING = lbfgs.Stopping(iterations=200, plateau_iterations=25, plateau_drop=1e-4)
"""L-BFGS stops after 200 steps, or once the last 25 steps lowered the energy by less
than 1e-4 of it."""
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
    """`relocate_face` for each of `faces`, each minimised on its own (`lbfgs.minimise`
    takes every face's steps through the same numpy calls): a face's new places depend
    on its mesh alone, the same bits whichever faces are relocated with it. (One
    minimisation over a group's faces together, their steps shared, lost quality: G1
    xi 94.48 -> 94.22.)"""
    prepared = [_prepare(face) for face in faces]
    todo = [i for i, p in enumerate(prepared) if p is not None]
    out: list[np.ndarray | None] = [None] * len(faces)
    if not todo:
        return out
    energy = _Energy([prepared[i] for i in todo])
    solved = lbfgs.minimise(energy, [prepared[i].flat[prepared[i].movable].ravel() for i in todo],
                            np.array([0.1 * prepared[i].typical for i in todo]), STOPPING)
    for i, x in zip(todo, solved):
        out[i] = _finish(faces[i], prepared[i], x.reshape(-1, 2))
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
    """The function L-BFGS minimises over the movable nodes' plane coordinates, for any
    of the prepared faces (`lbfgs.Energy`): each face's value and the gradient."""

    KEPT = 3
    """Batches kept, the latest used: the faces still being minimised (asked at every
    step) and the few of a line search's backtracking."""

    def __init__(self, faces: list[_Prepared]):
        self.faces = faces
        self._batches: dict[tuple[int, ...], _Batch] = {}

    def __call__(self, x: np.ndarray, problems: np.ndarray):
        key = tuple(problems.tolist())
        batch = self._batches.pop(key, None) or _Batch([self.faces[k] for k in key])
        self._batches[key] = batch
        while len(self._batches) > self.KEPT:
            del self._batches[next(iter(self._batches))]
        return batch(x)


class _Batch:
    """Faces' energies, laid end to end. Every corner of every element is one row: its
    node, the next and the previous corner's nodes (the edge to the next corner is the
    element's edge), and the element's turn; the quads' rows come first, four per quad,
    face after face, then the triangles'. Each face's value is summed over its own rows
    in their order, and each node's gradient over the rows that use it, so a face's
    figures are the same bits whichever faces are beside it."""

    def __init__(self, faces: list[_Prepared]):
        offset = np.concatenate([[0], np.cumsum([len(f.flat) for f in faces])[:-1]]).astype(np.int64)
        ids = np.arange(len(faces))
        quads = np.concatenate([np.zeros((0, 4), dtype=np.int64)] + [f.quads + o for f, o in zip(faces, offset)])
        trias = np.concatenate([np.zeros((0, 3), dtype=np.int64)] + [f.trias + o for f, o in zip(faces, offset)])
        quad_face = np.repeat(ids, [len(f.quads) for f in faces])
        tria_face = np.repeat(ids, [len(f.trias) for f in faces])
        self.corner_face = np.concatenate([np.repeat(quad_face, 4), np.repeat(tria_face, 3)])
        self.movable = np.concatenate([f.movable + o for f, o in zip(faces, offset)])
        # the plane coordinates one array each: the arithmetic below is the same, element
        # for element, as on (n, 2) rows, without strided columns and their views
        self.flat_x = np.concatenate([f.flat[:, 0] for f in faces])
        self.flat_y = np.concatenate([f.flat[:, 1] for f in faces])
        typical = np.array([f.typical for f in faces])
        self.shortest2 = ((1e-12 * typical) ** 2)[self.corner_face]
        self.log_typical = np.log(typical)[self.corner_face]
        self.n_quad_corners = 4 * len(quads)
        self.node = np.concatenate([quads.ravel(), trias.ravel()])
        # the rows of each corner's next and previous corner in its element
        self.next_corner = np.concatenate([_turned(len(quads), 4, 1), 4 * len(quads) + _turned(len(trias), 3, 1)])
        self.prev_corner = np.concatenate([_turned(len(quads), 4, -1), 4 * len(quads) + _turned(len(trias), 3, -1)])
        self.sign = np.concatenate([np.repeat(f.quad_sign, 4) for f in faces]
                                   + [np.repeat(f.tria_sign, 3) for f in faces])
        self.n, self.n_faces = len(self.flat_x), len(faces)

    def __call__(self, x: np.ndarray):
        px, py = self.flat_x.copy(), self.flat_y.copy()
        px[self.movable], py[self.movable] = x[0::2], x[1::2]
        cx, cy = px[self.node], py[self.node]
        nx, ny = cx[self.next_corner] - cx, cy[self.next_corner] - cy  # the edge to the next corner
        qx, qy = -nx[self.prev_corner], -ny[self.prev_corner]  # the edge to the previous one
        cross = nx * qy - ny * qx
        dot = nx * qx + ny * qy
        angle = np.arctan2(cross, dot) * self.sign
        q = self.n_quad_corners
        penalty, slope = np.empty_like(angle), np.empty_like(angle)
        penalty[:q], slope[:q] = _corner_penalty(angle[:q], True)
        penalty[q:], slope[q:] = _corner_penalty(angle[q:], False)
        closing = np.minimum(angle - _FIVE_DEGREES, 0.0)
        penalty += 100.0 * closing ** 2
        slope = (slope + 200.0 * closing) * self.sign
        # d angle = (dot d cross - cross d dot) / (cross^2 + dot^2)
        norm2 = np.maximum(cross ** 2 + dot ** 2, 1e-300)
        by_cross, by_dot = slope * dot / norm2, -slope * cross / norm2
        edge_x, edge_y = self._lengths(nx, ny, penalty)
        value = np.bincount(self.corner_face, weights=penalty, minlength=self.n_faces)
        next_x = by_cross * qy + by_dot * qx  # by the next corner's node, then by the previous one's
        next_x += edge_x
        next_y = -by_cross * qx + by_dot * qy
        next_y += edge_y
        prev_x = -by_cross * ny + by_dot * nx
        prev_y = by_cross * nx + by_dot * ny
        # a corner's node is its previous corner's next and its next corner's previous
        own_x = next_x[self.prev_corner] + prev_x[self.next_corner] - (next_x + prev_x)
        own_y = next_y[self.prev_corner] + prev_y[self.next_corner] - (next_y + prev_y)
        grad_x = np.bincount(self.node, weights=own_x, minlength=self.n)
        grad_y = np.bincount(self.node, weights=own_y, minlength=self.n)
        grad = np.empty(2 * len(self.movable))
        grad[0::2], grad[1::2] = grad_x[self.movable], grad_y[self.movable]
        return value, grad

    def _lengths(self, edge_x: np.ndarray, edge_y: np.ndarray, value: np.ndarray):
        """The edge-length terms, added to each corner's `value` (a corner's term is
        that of its edge to the next corner; an element's pairs of edges are counted at
        its first corner), and their gradient by each corner's edge to the next."""
        length2 = np.maximum(edge_x ** 2 + edge_y ** 2, self.shortest2)
        log_length = 0.5 * np.log(length2)
        pull = log_length - self.log_typical
        value += LENGTH_WEIGHT * pull ** 2
        by_log = 2.0 * LENGTH_WEIGHT * pull
        q = self.n_quad_corners
        for part, k in ((slice(0, q), 4), (slice(q, None), 3)):
            logs = [log_length[part][i::k] for i in range(k)]  # every element's edge i
            pull_by = [np.zeros(len(logs[0])) for _ in range(k)]
            total = np.zeros(len(logs[0]))
            for i, j in _PAIRS[k]:  # each pair of the element's edges once
                ratio = logs[i] - logs[j]
                excess = np.maximum(ratio - _LOG_ASPECT, 0.0) + np.minimum(ratio + _LOG_ASPECT, 0.0)
                total += excess ** 2
                pull_by[i] += excess
                pull_by[j] -= excess
            value[part][0::k] += ASPECT_WEIGHT * total  # an element's pairs counted at its first corner
            for i in range(k):
                by_log[part][i::k] += 2.0 * ASPECT_WEIGHT * pull_by[i]
        scale = by_log / length2
        return scale * edge_x, scale * edge_y


def _turned(n_elements: int, k: int, by: int) -> np.ndarray:
    """For the corners of `n_elements` elements of `k` corners, row after row, the row of
    the corner `by` places further round the same element."""
    corners = np.arange(n_elements * k).reshape(-1, k)
    return np.roll(corners, -by, axis=1).ravel()


_PAIRS = {k: [(i, j) for i in range(k) for j in range(i + 1, k)] for k in (3, 4)}
_LOG_ASPECT = float(np.log(ASPECT_LIMIT))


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
    meshes, places = [], []
    for face in sorted(wanted & set(elements)):
        quads, trias = (np.concatenate([np.zeros((0, k), dtype=np.int64)]
                                       + [c for c in elements[face] if c.shape[1] == k]) for k in (4, 3))
        nodes = np.unique(np.concatenate([quads.ravel(), trias.ravel()]))
        inner = ~np.isin(nodes, fixed) & ~np.isin(nodes, _boundary_nodes(quads, trias))
        rows = row_of[np.searchsorted(sorted_ids, nodes)]
        meshes.append(FaceMesh(raw.coords[rows], np.searchsorted(nodes, quads), np.searchsorted(nodes, trias), inner))
        places.append(rows[inner])
    moved = 0
    for rows, new in zip(places, relocate_faces(meshes)):
        if new is not None:
            raw.coords[rows] = new
            moved += 1
    return moved


def _boundary_nodes(quads: np.ndarray, trias: np.ndarray) -> np.ndarray:
    """The nodes on edges that only one of the elements uses."""
    edges = [np.stack([el, np.roll(el, -1, axis=1)], axis=-1).reshape(-1, 2) for el in (quads, trias) if len(el)]
    edges = np.sort(np.concatenate(edges), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    return np.unique(unique[count == 1])
