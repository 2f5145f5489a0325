"""Which faces are four-sided patches that can be meshed structured (`face_layout`)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..manifest import Manifest
from .topology import Topology


@dataclass(frozen=True)
class Patch:
    """A face meshed as a structured (transfinite) quad patch; all manifest indices."""

    face: int
    corners: tuple[int, ...]
    """Its four corner vertices, in the order the boundary is walked."""
    long_sides: tuple[tuple[int, ...], tuple[int, ...]]
    """Two opposite sides (edges in walking order); along a web strip its length."""
    height_sides: tuple[tuple[int, ...], tuple[int, ...]]
    """The other two; across a web strip its height."""

    @property
    def sides(self) -> tuple[tuple[int, ...], ...]:
        return self.long_sides + self.height_sides

    def opposite_pairs(self):
        return (self.long_sides, self.height_sides)


def boundary_cycle(edges: list[int], ends: dict[int, tuple[int, ...]]):
    """Order a single closed loop of edges; [(edge, start vertex, end vertex)] or None."""
    if len(edges) < 3:
        return None
    at: dict[int, list[int]] = {}  # vertex -> its edges, in the order of `edges`
    for e in edges:
        pair = ends[e]
        if len(pair) != 2 or pair[0] == pair[1]:
            return None
        for v in pair:
            here = at.get(v)
            if here is None:
                at[v] = [e]
            else:
                here.append(e)
    for here in at.values():
        if len(here) != 2:
            return None
    # every vertex has two edges: from each, the walk goes on along the other one
    first = edges[0]
    v0, v = ends[first]
    out = [(first, v0, v)]
    came = first
    while v != v0:
        one, other = at[v]
        e = other if one == came else one
        if e == came:  # an edge listed twice
            return None
        a, b = ends[e]
        w = b if a == v else a
        out.append((e, v, w))
        came = e
        v = w
    return out if len(out) == len(edges) else None


def face_layout(manifest: Manifest, topology: Topology, face: int, corner_angle: float = 30.0,
                notched_rows: bool = False) -> Patch | None:
    """A single-loop face with exactly 4 corners (turning angle > corner_angle degrees),
    as 4 sides; for web strips the sides alternate height, long. With `notched_rows`, a
    web strip notched by an opening as one row (`notch_layout`). None otherwise."""
    cyc = boundary_cycle(topology.face_edges[face], topology.edge_vertices)
    if cyc is None:
        return None
    roles = [manifest.edge(e).roles for e, _, _ in cyc]
    if notched_rows and manifest.face(face).role == "web_strip" and any("opening" in r for r in roles):
        patch = notch_layout(face, cyc, roles)
        return None if patch is None or steep_opening_edge(manifest, topology, patch) else patch
    tangents = topology.tangent_tuples()
    tang = []  # (start, end) unit tangents of each edge, walking the loop
    for e, a, _ in cyc:
        t = tangents.get(e)
        if t is None:
            return None
        t0, t1 = t
        if topology.edge_vertices[e][0] != a:  # walked backwards
            t0, t1 = (-t1[0], -t1[1], -t1[2]), (-t0[0], -t0[1], -t0[2])
        tang.append((t0, t1))
    n = len(cyc)
    cos_lim = math.cos(math.radians(corner_angle))
    # the vertex between cyc[i-1] and cyc[i] is a corner when the direction turns enough
    starts = []
    for i in range(n):
        (x, y, z), (u, v, w) = tang[i - 1][1], tang[i][0]
        if x * u + y * v + z * w < cos_lim:
            starts.append(i)
    if len(starts) != 4:
        return None
    sides = []
    for k in range(4):
        i, j = starts[k], starts[(k + 1) % 4]
        idx = list(range(i, j)) if j > i else list(range(i, n)) + list(range(0, j))
        sides.append(tuple(cyc[m][0] for m in idx))
    corners = tuple(cyc[i][1] for i in starts)

    def height(side):
        return all("web_height" in manifest.edge(e).roles for e in side)

    if height(sides[1]) and height(sides[3]) and not (height(sides[0]) and height(sides[2])):
        return Patch(face, corners, (sides[0], sides[2]), (sides[1], sides[3]))
    return Patch(face, corners, (sides[1], sides[3]), (sides[0], sides[2]))


def notch_layout(face: int, cyc, roles) -> Patch | None:
    """A web strip notched by one opening as one structured row: the loop is a height
    edge, the split-line pieces up to the opening, the opening's edges, the pieces on
    its other side, the other height edge and the strip's far long side. The corners are
    the height edges' ends; the far side faces the split-line pieces and the opening's
    edges together, so each element runs from the far side to the split line or the
    opening, one across. None for any other loop (two openings in one piece, a height
    edge missing)."""
    n = len(cyc)
    height = [i for i in range(n) if "web_height" in roles[i]]
    if len(height) != 2:
        return None
    opening = {i for i in range(n) if "opening" in roles[i]}
    for first, last in ((height[0], height[1]), (height[1], height[0])):
        walk = [(first + 1 + k) % n for k in range(n)]
        at = walk.index(last)
        inner, outer = walk[:at], walk[at + 1:-1]
        if not outer or opening & set(outer) or not opening & set(inner):
            continue
        marks = [i in opening for i in inner]
        a, b = marks.index(True), len(marks) - marks[::-1].index(True)
        if not all(marks[a:b]):
            return None  # the opening's edges are not one run: two openings
        edge = [c[0] for c in cyc]
        start = [c[1] for c in cyc]
        corners = (start[first], start[walk[0]], start[last], start[walk[at + 1]])
        long_sides = (tuple(edge[i] for i in inner), tuple(edge[i] for i in outer))
        return Patch(face, corners, long_sides, ((edge[first],), (edge[last],)))
    return None


STEEP_EDGE_COS = 0.5
"""A straight opening edge closer than 60 degrees to the height direction (a rounded
rectangle's side across the strip) would face a stretch of the far side in one row:
the element between them folds to a sliver (measured on double_bottom: angles of 180)."""


def steep_opening_edge(manifest: Manifest, topology: Topology, patch: Patch, min_share: float = 0.0) -> bool:
    """Whether a straight opening edge of a notched strip's row runs steeply across the
    strip (against the direction of its far side), at least `min_share` of the strip's
    height long."""
    inner, _ = patch.long_sides
    height = min(manifest.edge(side[0]).length for side in patch.height_sides)
    # the far side runs between the height edges' far ends, the patch's last and first corners
    along = np.asarray(manifest.vertex(patch.corners[0]).xyz, dtype=float) - manifest.vertex(patch.corners[3]).xyz
    if float(np.linalg.norm(along)) <= 0:
        return True
    along = along / np.linalg.norm(along)
    for e in inner:
        entry = manifest.edge(e)
        if "opening" not in entry.roles or len(topology.edge_vertices[e]) != 2:
            continue
        a, b = (np.asarray(manifest.vertex(v).xyz, dtype=float) for v in topology.edge_vertices[e])
        chord = float(np.linalg.norm(b - a))
        if chord <= 0 or abs(chord - entry.length) > 1e-3 * entry.length:
            continue  # a curve turns towards the far side gradually
        if abs(float((b - a) @ along)) / chord < STEEP_EDGE_COS and chord >= min_share * height:
            return True
    return False


def notch_layout_of(manifest: Manifest, topology: Topology, face: int) -> Patch | None:
    """`notch_layout` of a web strip face notched by an opening; None for any other face.
    Laid out once per face (`Topology.once`)."""
    return topology.once("notch layout", face, lambda: _notch_layout_of(manifest, topology, face))


def _notch_layout_of(manifest: Manifest, topology: Topology, face: int) -> Patch | None:
    cyc = boundary_cycle(topology.face_edges[face], topology.edge_vertices)
    if cyc is None:
        return None
    roles = [manifest.edge(e).roles for e, _, _ in cyc]
    if not any("opening" in r for r in roles):
        return None
    return notch_layout(face, cyc, roles)
