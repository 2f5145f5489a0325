"""Which faces are four-sided patches that can be meshed structured (`face_layout`)."""
from __future__ import annotations

import math
from collections import defaultdict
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
    if len(edges) < 3 or any(len(ends[e]) != 2 or ends[e][0] == ends[e][1] for e in edges):
        return None
    at = defaultdict(list)
    for e in edges:
        for v in ends[e]:
            at[v].append(e)
    if any(len(es) != 2 for es in at.values()):
        return None
    first = edges[0]
    v0, v = ends[first]
    out = [(first, v0, v)]
    used = {first}
    while v != v0:
        nxt = [e for e in at[v] if e not in used]
        if not nxt:
            return None
        e = nxt[0]
        a, b = ends[e]
        w = b if a == v else a
        out.append((e, v, w))
        used.add(e)
        v = w
    return out if len(out) == len(edges) else None


def face_layout(manifest: Manifest, topology: Topology, face: int, corner_angle: float = 30.0) -> Patch | None:
    """A single-loop face with exactly 4 corners (turning angle > corner_angle degrees),
    as 4 sides; for web strips the sides alternate height, long. None otherwise."""
    cyc = boundary_cycle(topology.face_edges[face], topology.edge_vertices)
    if cyc is None:
        return None
    tang = []
    for e, a, _ in cyc:
        t = topology.edge_tangents.get(e)
        if t is None:
            return None
        t0, t1 = t
        if topology.edge_vertices[e][0] != a:  # walked backwards
            t0, t1 = -t1, -t0
        tang.append((t0, t1))
    n = len(cyc)
    cos_lim = math.cos(math.radians(corner_angle))
    # the vertex between cyc[i-1] and cyc[i] is a corner when the direction turns enough
    starts = [i for i in range(n) if float(np.dot(tang[i - 1][1], tang[i][0])) < cos_lim]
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
