"""The plan's own transfinite interpolation (`mesher.transfinite`), held to gmsh's
transfinite mesher on faces it meshes by itself, and its pieces to their definitions."""
from __future__ import annotations

import numpy as np
import pytest

from mesher.transfinite import corner_sicn, face_loop, grid, grid_quads

CORNERS = [(0, 0, 0), (1000, 0, 0), (900, 700, 0), (100, 600, 0)]


def _gmsh_transfinite(corners, nodes_per_side, progressions):
    """gmsh's own grid on a plane quad: its inner nodes in gmsh's order, its quads as rows
    of the boundary loop (from the first corner towards the second) and the inner
    nodes, the loop's positions, and gmsh's minSICN of each quad."""
    import gmsh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("quad")
        occ = gmsh.model.occ
        points = [occ.addPoint(*p) for p in corners]
        lines = [occ.addLine(points[i], points[(i + 1) % 4]) for i in range(4)]
        surface = occ.addPlaneSurface([occ.addCurveLoop(lines)])
        occ.synchronize()
        for line, count, progression in zip(lines, nodes_per_side, progressions):
            gmsh.model.mesh.setTransfiniteCurve(line, count, "Progression", progression)
        gmsh.model.mesh.setTransfiniteSurface(surface, "Left", points)
        gmsh.model.mesh.setRecombine(2, surface)
        gmsh.model.mesh.generate(2)
        loop_tags, loop_xyz = [], []
        for k, line in enumerate(lines):
            tags, xyz, par = gmsh.model.mesh.getNodes(1, line, includeBoundary=False)
            xyz = np.asarray(xyz).reshape(-1, 3)[np.argsort(par)]
            tags = np.asarray(tags)[np.argsort(par)]
            if len(xyz) and np.linalg.norm(xyz[0] - corners[k]) > np.linalg.norm(xyz[-1] - corners[k]):
                xyz, tags = xyz[::-1], tags[::-1]
            corner_tag = gmsh.model.mesh.getNodes(0, points[k])[0][0]
            loop_tags += [corner_tag] + list(tags)
            loop_xyz += [corners[k]] + list(xyz)
        inner_tags, inner_xyz, _ = gmsh.model.mesh.getNodes(2, surface, includeBoundary=False)
        _, elements, element_nodes = gmsh.model.mesh.getElements(2, surface)
        sicn = gmsh.model.mesh.getElementQualities(elements[0], "minSICN")
        row = {int(t): r for r, t in enumerate(list(loop_tags) + list(inner_tags))}
        quads = np.vectorize(row.get)(np.asarray(element_nodes[0]).reshape(-1, 4))
        return np.asarray(inner_xyz).reshape(-1, 3), quads, np.asarray(loop_xyz, dtype=float), np.asarray(sicn)
    finally:
        gmsh.finalize()


@pytest.mark.parametrize("nodes_per_side, progressions", [
    ((6, 5, 6, 5), (1.3, 1.0, 1.0, 1.2)),  # graded sides facing even ones: the averaged spacing matters
    ((9, 4, 9, 4), (1.0, 1.0, 1.0, 1.0)),
    ((2, 7, 2, 7), (1.0, 1.1, 1.0, 1.0)),  # one element along
])
def test_grid_is_gmsh_s_transfinite_grid(nodes_per_side, progressions):
    gmsh_inner, gmsh_quads, loop, gmsh_sicn = _gmsh_transfinite(CORNERS, nodes_per_side, progressions)
    L, H = nodes_per_side[0] - 1, nodes_per_side[1] - 1
    inner, quads = grid(loop, (0, L, L + H, 2 * L + H))
    assert inner.shape == gmsh_inner.shape
    assert np.all(np.abs(inner - gmsh_inner) < 1e-9)  # the same nodes, in gmsh's order
    assert np.array_equal(np.sort(quads, axis=1), np.sort(gmsh_quads, axis=1))  # the same elements, in its order
    points = np.concatenate([loop, inner])[quads]
    normal = np.array([0.0, 0.0, 1.0])
    ours = corner_sicn(points, normal)
    assert np.allclose(np.abs(ours), gmsh_sicn, atol=1e-9)
    # k faces of one shape at once: each as on its own
    moved = loop + np.array([5000.0, -300.0, 0.0])
    both, same_quads = grid(np.stack([loop, moved]), (0, L, L + H, 2 * L + H))
    assert np.array_equal(same_quads, quads)
    assert np.array_equal(both[0], inner) and np.all(np.abs(both[1] - (inner + [5000.0, -300.0, 0.0])) < 1e-9)


def test_grid_refuses_sides_of_unequal_counts():
    loop = np.zeros((10, 3))
    assert grid(loop, (0, 3, 5, 7)) is None  # 3 along the first side, 2 along the third
    assert grid(loop, (1, 3, 5, 8)) is None  # the loop does not start at a corner


def test_grid_quads_use_every_node_and_tile_the_grid():
    L, H = 4, 3
    n = 2 * (L + H)
    quads = grid_quads(n, L, H)
    assert quads.shape == (L * H, 4)
    assert sorted(set(quads.ravel())) == list(range(n + (L - 1) * (H - 1)))
    edges = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    _, times = np.unique(edges, axis=0, return_counts=True)
    assert np.count_nonzero(times == 1) == n and set(times) == {1, 2}  # the loop once, the inside twice


def test_corner_sicn_is_the_least_corner_s_and_signed():
    square = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]], dtype=float)
    oblong = square * [2.0, 1.0, 1.0]
    z = np.array([0.0, 0.0, 1.0])
    assert corner_sicn(square, z) == pytest.approx([1.0])
    assert corner_sicn(oblong, z) == pytest.approx([0.8])
    assert corner_sicn(square[:, ::-1], z) == pytest.approx([-1.0])  # turned against the normal
    assert corner_sicn(np.concatenate([square, oblong]), normals=np.stack([z, -z])) == pytest.approx([1.0, -0.8])


def test_face_loop_starts_at_the_first_corner_towards_the_second():
    # a square, vertices 1..4, edges 10 (1-2), 11 (3-2, backwards), 12 (3-4), 13 (4-1); 2 nodes inside each edge
    ends = {10: (1, 2), 11: (3, 2), 12: (3, 4), 13: (4, 1)}
    inside = {e: [100 * e + 1, 100 * e + 2] for e in ends}  # along each edge from its first vertex
    cycle = [(10, 1, 2), (11, 2, 3), (12, 3, 4), (13, 4, 1)]

    def edge_nodes(edge, start):
        return inside[edge] if ends[edge][0] == start else inside[edge][::-1]

    loop = face_loop(cycle, (1, 2, 3, 4), edge_nodes, lambda v: v)
    assert loop.nodes.tolist() == [1, 1001, 1002, 2, 1102, 1101, 3, 1201, 1202, 4, 1301, 1302]
    assert loop.corner_rows == (0, 3, 6, 9)
    back = face_loop(cycle, (2, 1, 4, 3), edge_nodes, lambda v: v)  # the other way round, from vertex 2
    assert back.nodes.tolist() == [2, 1002, 1001, 1, 1302, 1301, 4, 1202, 1201, 3, 1101, 1102]
    assert back.corner_rows == (0, 3, 6, 9)
    assert face_loop(cycle, (1, 3, 2, 4), edge_nodes, lambda v: v) is None  # corners out of order
    assert face_loop(cycle, (1, 2, 3, 9), edge_nodes, lambda v: v) is None  # a corner off the loop
