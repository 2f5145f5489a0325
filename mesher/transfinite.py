"""Structured faces meshed from their curves' nodes alone: transfinite interpolation.

A structured patch's grid follows from the nodes on its four sides: each inner node is
the transfinite (Coons) interpolation of the sides at parameters u, v: the share of the
length up to the node's column (row), the segments' lengths averaged over the two
facing sides. An engine does the same on the surface's parameter plane and maps the result
onto the surface; on a plane that map is affine, so the same interpolation done on the
nodes' positions gives the same points (to rounding). Done here, a plane's structured
faces need no engine model of their own (on the 30 x 30 grid the face groups spent 96 %
of their structured faces' time building and reading gmsh models, 4 % meshing them).

No engine: the caller gives each face's boundary cycle (`mesher.plan.structured.boundary_cycle`),
its patch's corners and the curves' nodes.

    loop = face_loop(cycle, corners, edge_nodes, vertex_node)
    inner, quads = grid(coords_of(loop.nodes), loop.corner_rows)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class FaceLoop:
    nodes: np.ndarray
    """The boundary's node numbers once round, from the patch's first corner towards its second."""
    corner_rows: tuple[int, int, int, int]
    """Where the patch's four corners are in `nodes` (the first at 0)."""


def face_loop(cycle, corners, edge_nodes, vertex_node) -> FaceLoop | None:
    """The boundary of a face as one list of nodes. `cycle`: [(edge, from vertex, to
    vertex)] walking its single loop; `corners`: the patch's four corner vertices in the
    order its sides run; `edge_nodes(edge, start)`: the nodes inside an edge, in the
    direction it is walked (from vertex `start`); `vertex_node(v)`: a
    vertex's node. The walk starts at the first corner and goes the way that meets the
    second corner before the fourth, as an engine's transfinite mesher orders it. None
    where the corners are not on the loop in that order."""
    nodes: list[int] = []  # plain ints: a face's few nodes cost numpy more in calls than in work
    at_vertex: dict[int, int] = {}
    for edge, start, _end in cycle:
        at_vertex.setdefault(start, len(nodes))
        nodes.append(int(vertex_node(start)))
        nodes.extend(np.asarray(edge_nodes(edge, start)).tolist())
    if any(c not in at_vertex for c in corners) or len(set(corners)) != 4:
        return None
    n = len(nodes)
    first = at_vertex[corners[0]]
    ahead = {c: (at_vertex[c] - first) % n for c in corners[1:]}
    if ahead[corners[1]] > ahead[corners[3]]:  # the second corner comes last this way round: walk the other way
        walked = nodes[first::-1] + nodes[:first:-1]
        ahead = {c: (n - r) % n for c, r in ahead.items()}
    else:
        walked = nodes[first:] + nodes[:first]
    rows = (0, ahead[corners[1]], ahead[corners[2]], ahead[corners[3]])
    if not rows[0] < rows[1] < rows[2] < rows[3]:
        return None
    return FaceLoop(np.array(walked, dtype=np.int64), rows)


def grid(loop: np.ndarray, corner_rows: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray] | None:
    """The structured grid inside a boundary loop. `loop`: (n, 3) node positions once round
    from the first corner, or (k, n, 3) for k faces of the same shape; `corner_rows`: the
    corners' rows in it. Returns the inner nodes ((L - 1)(H - 1), 3) (or (k, ..., 3)),
    column by column, and the quads (L H, 4), the same for all k, as rows of `loop`
    followed by the inner nodes; None where opposite sides have different numbers of
    segments (L along the first and third sides, H along the others)."""
    loop = np.asarray(loop, dtype=float)
    one = loop.ndim == 2
    loops = loop[None] if one else loop
    n = loops.shape[1]
    if not sides_match(n, corner_rows):
        return None
    n1, n2, n3, n4 = corner_rows
    L, H = n2 - n1, n3 - n2
    i, j = np.arange(1, L), np.arange(1, H)
    columns = np.arange(L + 1)  # the first side's nodes and, facing them, the third's
    first_side, third_side = loops[:, columns], loops[:, (2 * L + H - columns) % n]
    rows = np.arange(H + 1)  # the fourth side's nodes and, facing them, the second's
    fourth_side, second_side = loops[:, (2 * L + 2 * H - rows) % n], loops[:, L + rows]
    u = _shares(first_side, third_side)[:, 1:-1, None, None]  # columns 1 .. L - 1
    v = _shares(fourth_side, second_side)[:, None, 1:-1, None]  # rows 1 .. H - 1
    first, third = loops[:, i][:, :, None], loops[:, n4 - i][:, :, None]  # at column i
    second, fourth = loops[:, n2 + j][:, None], loops[:, (n4 + H - j) % n][:, None]  # at row j
    s1, s2, s3, s4 = (loops[:, c][:, None, None] for c in (n1, n2, n3, n4))
    inner = ((1.0 - u) * fourth + u * second + (1.0 - v) * first + v * third
             - ((1.0 - u) * (1.0 - v) * s1 + u * (1.0 - v) * s2 + u * v * s3 + (1.0 - u) * v * s4))
    inner = inner.reshape(len(loops), -1, 3)
    return (inner[0] if one else inner), grid_quads(n, L, H)


def sides_match(n: int, corner_rows: tuple[int, int, int, int]) -> bool:
    """Whether a loop of `n` nodes with its corners at `corner_rows` (the first at 0) has
    as many segments on each side as on the one facing it, at least one each."""
    n1, n2, n3, n4 = corner_rows
    L, H = n2 - n1, n3 - n2
    return n1 == 0 and L >= 1 and H >= 1 and n4 - n3 == L and n - n4 == H


def grid_quads(n: int, L: int, H: int) -> np.ndarray:
    """A structured grid's quads (L H, 4), column by column, as rows of its boundary loop
    (n nodes from the first corner) followed by its inner nodes."""
    table = np.empty((L + 1, H + 1), dtype=np.int64)  # the node at column i, row j
    table[:, 0] = np.arange(L + 1)
    table[L, :] = L + np.arange(H + 1)
    table[:L, H] = 2 * L + H - np.arange(L)
    table[0, 1:H] = 2 * L + 2 * H - np.arange(1, H)
    table[1:L, 1:H] = n + np.arange((L - 1) * (H - 1)).reshape(L - 1, H - 1)
    return np.stack([table[:-1, :-1], table[1:, :-1], table[1:, 1:], table[:-1, 1:]], axis=-1).reshape(-1, 4)


def _shares(one: np.ndarray, other: np.ndarray) -> np.ndarray:
    """The interpolation parameter at each node of two facing sides ((k, m, 3), walked
    the same way): the length so far over the whole, each segment's length the mean of
    the two sides' (so that it does not depend on which side the walk starts from), as
    gmsh's transfinite mesher takes it."""
    def lengths(side):
        d = np.diff(side, axis=1)
        return np.sqrt(np.einsum("kij,kij->ki", d, d))

    so_far = np.cumsum(0.5 * (lengths(one) + lengths(other)), axis=1)
    so_far = np.concatenate([np.zeros((len(so_far), 1)), so_far], axis=1)
    return so_far / so_far[:, -1:]


def corner_sicn(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The signed inverse condition number of each quad ((k, 4, 3) corner positions),
    the least of its corners': 2 (a x b).normal / (|a|^2 + |b|^2) with a, b the edges
    from the corner to the next and to the previous one. It is the engines' minSICN for
    a flat quad (gmsh's, checked on rectangles, trapezoids and kites): 1 for a square,
    0.8 for a 2:1 rectangle, negative for a corner turned against `normals` (one (3,)
    for all the quads, or a row per quad, (k, 3))."""
    points = np.asarray(points, dtype=float)
    ahead = np.roll(points, -1, axis=1) - points
    behind = np.roll(points, 1, axis=1) - points
    normals = np.broadcast_to(np.asarray(normals, dtype=float), (len(points), 3))
    turn = np.einsum("kij,kj->ki", np.cross(ahead, behind), normals)
    scale = np.einsum("kij,kij->ki", ahead, ahead) + np.einsum("kij,kij->ki", behind, behind)
    with np.errstate(divide="ignore", invalid="ignore"):
        sicn = np.where(scale > 0, 2.0 * turn / scale, -1.0)
    return sicn.min(axis=1) if len(sicn) else np.zeros(0)
