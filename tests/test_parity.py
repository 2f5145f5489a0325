"""Even boundaries (mesher.plan.parity): faces meshed into quads get an even number of
boundary segments where one more segment on a free edge can give it."""
from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mesher import manifest as manifest_mod  # noqa: E402
from mesher.plan import Topology  # noqa: E402
from mesher.plan.parity import even_boundaries, odd_faces  # noqa: E402
from mesher.run import mesh_folder  # noqa: E402


def strip_of_faces() -> Topology:
    """Faces 1 | 2 | 3 side by side: edge 12 between faces 1 and 2, edge 23 between 2
    and 3; each face has its own top (1x), bottom (2x) and faces 1 and 3 an outer side."""
    return Topology(face_edges={1: [10, 12, 11, 21], 2: [12, 23, 12 + 100, 22 + 100], 3: [23, 30, 13, 23 + 100]},
                    edge_vertices={}, edge_tangents={})


def test_an_edge_between_two_odd_faces_mends_both():
    topo = strip_of_faces()
    counts = {10: 3, 12: 3, 11: 4, 21: 5,      # face 1: 15, odd
              23: 3, 112: 4, 122: 5,           # face 2: 3 + 3 + 4 + 5 = 15, odd
              30: 3, 13: 4, 123: 5}            # face 3: 3 + 3 + 4 + 5 = 15, odd
    length = {e: 100.0 for e in counts}
    length[12] = 300.0  # the longest shared edge is preferred
    faces = [1, 2, 3]
    assert odd_faces(topo, counts, faces) == {1, 2, 3}
    bumped = even_boundaries(topo, counts, faces, fixed=set(), length=length)
    assert bumped[12] == 4  # faces 1 and 2 by their shared edge
    assert len(bumped) == 2  # face 3 by an edge of its own
    assert not odd_faces(topo, {**counts, **bumped}, faces)


def test_fixed_edges_and_structured_neighbours_are_never_touched():
    topo = Topology(face_edges={1: [1, 2, 3, 4], 2: [3, 5, 6, 7]}, edge_vertices={}, edge_tangents={})
    counts = {1: 2, 2: 2, 3: 3, 4: 2, 5: 3, 6: 2, 7: 2}  # face 1 odd (9), face 2 even (10)
    # face 2 structured (not in faces), edges 1 and 4 fixed: only edge 2 may change
    bumped = even_boundaries(topo, counts, [1], fixed={1, 4}, length={e: 1.0 for e in counts})
    assert bumped == {2: 3}
    # nothing free: face 1 stays odd rather than spoiling face 2
    assert even_boundaries(topo, counts, [1], fixed={1, 2, 4}, length={e: 1.0 for e in counts}) == {}


def boundary_segments(conn_list) -> int:
    """Element sides used once within a face: its boundary segments (an embedded line
    inside it is used twice, once from each side)."""
    sides = Counter()
    for conn in conn_list:
        k = conn.shape[1]
        for i in range(k):
            a, b = conn[:, i], conn[:, (i + 1) % k]
            for pair in zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist()):
                sides[pair] += 1
    return sum(1 for n in sides.values() if n == 1)


def test_meshed_faces_have_the_even_boundaries_the_plan_gave(repaired):
    folder = repaired("warped_patch")
    man = manifest_mod.read(folder / "manifest.json")
    result = mesh_folder(folder, isolated=False, jobs=2, extra={"even_boundaries": 1})
    m = result.mesh
    assert "faces_odd_boundary" in result.stats
    odd_after = 0
    for f in man.faces:
        parts = [m.quads[m.quad_face == f.index], m.trias[m.tria_face == f.index]]
        if boundary_segments([p for p in parts if len(p)]) % 2:
            odd_after += 1
    before = result.stats["faces_odd_boundary"]
    assert before > 0 and result.stats["edges_given_a_segment_for_even_faces"] > 0
    assert odd_after < before
