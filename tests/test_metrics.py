"""Tests of the metrics package on hand-made meshes with known answers."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

# the project is not necessarily installed in the test environment
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import metrics  # noqa: E402
from metrics import (  # noqa: E402
    MeshReadError,
    aspect_ratio,
    check_conformity,
    format_summary,
    is_folded,
    per_group,
    quad_angles,
    quad_eta,
    quality_summary,
    score_file,
    score_mesh,
    to_jsonable,
    tria_angles,
    warping,
)

S3 = math.sqrt(3.0)

UNIT_SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
RHOMBUS_60 = np.array([[0, 0, 0], [1, 0, 0], [1.5, S3 / 2, 0], [0.5, S3 / 2, 0]], float)
# arrow head: the corner at (1, 1) is reflex
ARROW = np.array([[0, 0, 0], [2, 1, 0], [0, 2, 0], [1, 1, 0]], float)
Q0 = np.array([[0, 1, 2, 3]])


def grid(nx, ny, h=1.0):
    """Structured nx x ny quad grid in the z = 0 plane."""
    x, y = np.meshgrid(np.arange(nx + 1) * h, np.arange(ny + 1) * h, indexing="ij")
    pts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    quads = np.column_stack([
        idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    ])
    return pts, quads


# --------------------------------------------------------------------------
# quality: per element
# --------------------------------------------------------------------------
def test_unit_square():
    assert np.allclose(quad_angles(UNIT_SQUARE, Q0), np.pi / 2)
    assert quad_eta(UNIT_SQUARE, Q0)[0] == pytest.approx(1.0)
    assert aspect_ratio(UNIT_SQUARE, Q0)[0] == pytest.approx(1.0)
    assert not is_folded(UNIT_SQUARE, Q0)[0]
    assert warping(UNIT_SQUARE, Q0)[0] == pytest.approx(0.0, abs=1e-12)
    s = quality_summary(UNIT_SQUARE, Q0, None)
    assert s["n_elements"] == 1 and s["n_quads"] == 1 and s["n_trias"] == 0
    assert s["eta_bar"] == pytest.approx(100.0)
    assert s["xi"] == pytest.approx(100.0)
    assert s["tau"] == pytest.approx(100.0)
    assert s["delta"] == pytest.approx(0.0)
    assert s["n_rule_violations"] == 0


def test_2d_nodes_are_accepted():
    s = quality_summary(UNIT_SQUARE[:, :2], Q0, None)
    assert s["eta_bar"] == pytest.approx(100.0)


def test_rhombus_60():
    ang = np.degrees(quad_angles(RHOMBUS_60, Q0)[0])
    assert np.allclose(ang, [60, 120, 60, 120])
    assert quad_eta(RHOMBUS_60, Q0)[0] == pytest.approx(2.0 / 3.0)
    s = quality_summary(RHOMBUS_60, Q0, None)
    assert s["eta_bar"] == pytest.approx(100 * 2 / 3)
    assert s["xi"] == pytest.approx(0.0)
    assert s["delta"] == pytest.approx(0.0)  # not irregular
    assert s["quads_angle_out_of_45_135"] == 0  # class rule satisfied
    assert s["min_angle_deg"] == pytest.approx(60.0)
    assert s["max_angle_deg"] == pytest.approx(120.0)


def test_rhombus_30_violates_angle_rule_but_is_regular():
    pts = np.array([[0, 0, 0], [1, 0, 0], [1 + S3 / 2, 0.5, 0], [S3 / 2, 0.5, 0]])
    s = quality_summary(pts, Q0, None)
    assert s["quads_angle_out_of_45_135"] == 1
    assert s["delta"] == pytest.approx(0.0)
    assert s["eta_bar"] == pytest.approx(100 * (1 - (2 / np.pi) * (np.pi / 3)))


def test_folded_arrow_quad():
    assert is_folded(ARROW, Q0)[0]
    assert quad_eta(ARROW, Q0)[0] == 0.0
    s = quality_summary(ARROW, Q0, None)
    assert s["eta_bar"] == 0.0
    assert s["n_folded"] == 1
    assert s["delta"] == pytest.approx(100.0)
    assert s["xi"] == 0.0
    assert s["quads_angle_out_of_45_135"] == 1


def test_folded_is_orientation_independent_and_catches_bowtie():
    assert not is_folded(UNIT_SQUARE, np.array([[0, 3, 2, 1]]))[0]  # clockwise
    assert is_folded(ARROW, np.array([[0, 3, 2, 1]]))[0]
    assert is_folded(UNIT_SQUARE, np.array([[0, 2, 1, 3]]))[0]  # bow-tie
    assert quad_eta(UNIT_SQUARE, np.array([[0, 2, 1, 3]]))[0] == 0.0


def test_sliver_triangle_is_irregular_by_aspect():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0.5, 5.5, 0]])
    t = np.array([[0, 1, 2]])
    ar = aspect_ratio(pts, t)[0]
    assert ar == pytest.approx(math.hypot(0.5, 5.5))
    assert ar >= 5
    assert tria_angles(pts, t).min() > np.radians(10)  # only the aspect is bad
    s = quality_summary(pts, None, t)
    assert s["delta"] == pytest.approx(100.0)
    assert s["trias_aspect_over_5"] == 1
    assert s["tau"] == pytest.approx(0.0)
    assert s["eta_bar"] is None  # no quads


def test_equilateral_triangle_is_regular():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0.5, S3 / 2, 0]])
    t = np.array([[0, 1, 2]])
    assert np.allclose(np.degrees(tria_angles(pts, t)), 60)
    s = quality_summary(pts, None, t)
    assert s["delta"] == 0.0 and s["trias_aspect_over_5"] == 0


def test_quad_aspect_threshold():
    rect = lambda w: np.array([[0, 0, 0], [w, 0, 0], [w, 1, 0], [0, 1, 0]], float)  # noqa: E731
    s3 = quality_summary(rect(3.0), Q0, None)
    assert s3["quads_aspect_over_3"] == 0 and s3["delta"] == 0.0  # 3 is allowed
    s31 = quality_summary(rect(3.1), Q0, None)
    assert s31["quads_aspect_over_3"] == 1 and s31["delta"] == 100.0
    assert s31["eta_bar"] == pytest.approx(100.0)  # eta ignores aspect


def test_tau_three_quads_one_tria():
    pts, quads = grid(3, 1)
    pts = np.vstack([pts, [[3.5, 0.5, 0.0]]])
    trias = np.array([[6, 7, 8]])  # uses (3,0) and (3,1) of the grid
    s = quality_summary(pts, quads, trias)
    assert s["n_elements"] == 4
    assert s["tau"] == pytest.approx(75.0)
    assert s["xi"] == pytest.approx(75.0)  # 3 perfect quads / |T| = 4


def test_warped_quad():
    z = 0.2
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, z], [0, 1, 0]])
    expected = math.degrees(math.acos(1.0 / (1.0 + z * z)))  # diagonal 0-2 split
    assert warping(pts, Q0)[0] == pytest.approx(expected)
    assert expected > 10
    s = quality_summary(pts, Q0, None)
    assert s["quads_warp_over_10"] == 1
    assert s["max_warp_deg"] == pytest.approx(expected)
    # mildly warped: below the limit
    pts[2, 2] = 0.05
    assert 0 < warping(pts, Q0)[0] < 10
    # angles computed in 3D: a square bent along the diagonal keeps 90 deg at 1, 3
    assert not is_folded(pts, Q0)[0]


def test_planar_skewed_quad_has_no_warp():
    pts = np.array([[0, 0, 0], [2, 0, 0], [2.5, 1, 0], [0.2, 1.3, 0]])
    assert warping(pts, Q0)[0] == pytest.approx(0.0, abs=1e-9)


def test_empty_mesh_does_not_crash():
    s = quality_summary(np.zeros((0, 3)), None, None)
    assert s["n_elements"] == 0
    assert s["eta_bar"] is None and s["xi"] is None and s["tau"] is None and s["delta"] is None
    assert s["min_angle_deg"] is None
    c = check_conformity(np.zeros((0, 3)), None, None)
    assert c["duplicate_nodes"] == 0 and c["hanging_nodes"] == 0 and c["free_edges"] == 0
    c = check_conformity(UNIT_SQUARE, [], [], beams=[])
    assert c["unused_nodes"] == 4


def test_bad_connectivity_shape_raises():
    with pytest.raises(ValueError):
        quality_summary(UNIT_SQUARE, np.array([[0, 1, 2]]), None)


# --------------------------------------------------------------------------
# conformity
# --------------------------------------------------------------------------
def test_grid_2x2_is_conforming():
    pts, quads = grid(2, 2)
    c = check_conformity(pts, quads, None)
    assert c["hanging_nodes"] == 0
    assert c["duplicate_nodes"] == 0
    assert c["free_edges"] == 8
    assert c["free_edge_array"].shape == (8, 2)
    assert c["non_manifold_edges"] == 0
    assert c["unused_nodes"] == 0
    assert c["n_edges"] == 12
    assert c["beams_off_shell_nodes"] is None


def test_planted_hanging_node_detected_once():
    pts = np.array([
        [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [1, 2, 0], [0, 2, 0],  # 2-quad strip
        [3, 0, 0], [3, 2, 0],  # big quad
    ], float)
    quads = np.array([[0, 1, 2, 3], [3, 2, 4, 5], [1, 6, 7, 4]])
    c = check_conformity(pts, quads, None)
    assert c["hanging_nodes"] == 1
    assert c["hanging_node_ids"].tolist() == [2]
    ex = c["hanging_node_examples"]
    assert len(ex) == 1
    assert ex[0]["node"] == 2 and ex[0]["xyz"] == [1.0, 1.0, 0.0]
    assert sorted(ex[0]["edge"]) == [1, 4]
    assert c["duplicate_nodes"] == 0


def test_hanging_node_in_3d_on_diagonal_edge():
    # edge from (0,0,0) to (4,4,4); a triangle of another plate has a corner
    # on it, strictly inside
    pts = np.array([[0, 0, 0], [4, 4, 4], [4, 0, 0], [1, 1, 1], [1, 5, 0], [0, 5, 1]], float)
    trias = np.array([[0, 2, 1], [3, 4, 5]])
    c = check_conformity(pts, None, trias)
    assert c["hanging_node_ids"].tolist() == [3]


def test_duplicate_nodes_detected():
    # two quads side by side whose shared edge nodes were not merged
    pts = np.array([
        [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
        [1, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1e-9, 0] + np.array([0, 1, 0]),
    ], float)
    quads = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    c = check_conformity(pts, quads, None)
    assert c["duplicate_nodes"] == 2
    assert c["duplicate_node_pairs"].tolist() == [[1, 4], [2, 7]]
    assert c["free_edges"] == 8  # the seam is open
    assert c["hanging_nodes"] == 0  # duplicates are not hanging nodes
    # explicit tolerance below the offset: only the exact duplicate remains
    c = check_conformity(pts, quads, None, tol=1e-12)
    assert c["duplicate_node_pairs"].tolist() == [[1, 4]]


def test_duplicates_match_brute_force():
    rng = np.random.default_rng(0)
    base = rng.random((300, 3))
    near = base[:40] + rng.normal(scale=1e-3, size=(40, 3))
    pts = np.vstack([base, near, base[:5]])
    tol = 2e-3
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    i, j = np.nonzero(np.triu(d <= tol, k=1))
    expected = sorted(zip(i.tolist(), j.tolist()))
    got = metrics.conformity.duplicate_node_pairs(pts, tol)
    assert sorted(map(tuple, got.tolist())) == expected


def test_hanging_nodes_match_brute_force():
    rng = np.random.default_rng(1)
    pts = rng.random((60, 3)).round(1)  # coarse lattice: many collinear triples
    trias = rng.integers(0, 60, size=(40, 3))
    trias = trias[(trias[:, 0] != trias[:, 1]) & (trias[:, 1] != trias[:, 2])
                  & (trias[:, 0] != trias[:, 2])]
    edges, _ = metrics.conformity.shell_edges(None, trias)
    cand = np.unique(trias)
    tol = 1e-6
    expected = set()
    for n in cand:
        for a, b in edges:
            if n in (a, b):
                continue
            pa, pb, p = pts[a], pts[b], pts[n]
            ab = pb - pa
            if ab @ ab == 0:
                continue
            t = (p - pa) @ ab / (ab @ ab)
            dist = np.linalg.norm(p - (pa + t * ab))
            if 0 < t < 1 and dist <= tol and np.linalg.norm(p - pa) > tol \
                    and np.linalg.norm(p - pb) > tol:
                expected.add(int(n))
    c = check_conformity(pts, None, trias, tol=tol)
    assert set(c["hanging_node_ids"].tolist()) == expected


def test_hanging_nodes_found_edge_pass_by_edge_pass_as_all_at_once(monkeypatch):
    """`hanging_nodes` holds the pieces and cells of `EDGES_PER_PASS` edges at a time: with
    passes of 7 edges it finds the same (node, edge) pairs as with every edge in one. The
    mesh: a 4 x 4 grid of unit quads whose cell (1, 1) is split in four, so the four
    mid-side nodes hang on its neighbours' edges."""
    xy = [(i, j) for j in range(5) for i in range(5)]
    at = {p: k for k, p in enumerate(xy)}
    quads = [[at[i, j], at[i + 1, j], at[i + 1, j + 1], at[i, j + 1]]
             for j in range(4) for i in range(4) if (i, j) != (1, 1)]
    for p in ((1.5, 1), (2, 1.5), (1.5, 2), (1, 1.5), (1.5, 1.5)):
        at[p] = len(xy)
        xy.append(p)
    for corner, a, c, b in (((1, 1), (1.5, 1), (1.5, 1.5), (1, 1.5)), ((2, 1), (2, 1.5), (1.5, 1.5), (1.5, 1)),
                            ((2, 2), (1.5, 2), (1.5, 1.5), (2, 1.5)), ((1, 2), (1, 1.5), (1.5, 1.5), (1.5, 2))):
        quads.append([at[corner], at[a], at[c], at[b]])
    pts = np.array([(x, y, 0.0) for x, y in xy])
    quads = np.array(quads)
    edges, _ = metrics.conformity.shell_edges(quads, None)
    cand = np.unique(quads)
    whole = metrics.conformity.hanging_nodes(pts, edges, cand, 1e-6)
    assert sorted(set(whole[0].tolist())) == sorted(at[p] for p in ((1.5, 1), (2, 1.5), (1.5, 2), (1, 1.5)))
    monkeypatch.setattr(metrics.conformity, "EDGES_PER_PASS", 7)
    assert len(edges) > 5 * 7
    passes = metrics.conformity.hanging_nodes(pts, edges, cand, 1e-6)
    assert np.array_equal(passes[0], whole[0]) and np.array_equal(passes[1], whole[1])


def test_non_manifold_t_junction_and_free_edges():
    # three quads sharing the edge (0,1): a plate with a web standing on it
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                    [1, -1, 0], [0, -1, 0], [1, 0, 1], [0, 0, 1]], float)
    quads = np.array([[0, 1, 2, 3], [1, 0, 5, 4], [0, 1, 6, 7]])
    c = check_conformity(pts, quads, None)
    assert c["non_manifold_edges"] == 1
    assert sorted(c["non_manifold_edge_array"][0].tolist()) == [0, 1]
    assert c["free_edges"] == 9
    assert c["hanging_nodes"] == 0


def test_beams_off_shell_and_unused_nodes():
    pts, quads = grid(1, 1)
    pts = np.vstack([pts, [[0, 0, 1], [5, 5, 5]]])  # node 4: rod end, node 5: unused
    beams = np.array([[0, 1], [0, 4]])
    c = check_conformity(pts, quads, None, beams=beams)
    assert c["beams_off_shell_nodes"] == 1
    assert c["beams_off_shell_node_ids"].tolist() == [4]
    assert c["unused_nodes"] == 1
    assert c["unused_node_ids"].tolist() == [5]


def test_duplicate_elements():
    c = check_conformity(UNIT_SQUARE, np.array([[0, 1, 2, 3], [1, 2, 3, 0]]), None)
    assert c["duplicate_elements"] == 1


def test_index_out_of_range_raises():
    with pytest.raises(ValueError):
        check_conformity(UNIT_SQUARE, np.array([[0, 1, 2, 9]]), None)


# --------------------------------------------------------------------------
# breakdown
# --------------------------------------------------------------------------
def test_per_group():
    pts = np.vstack([UNIT_SQUARE, RHOMBUS_60 + [5, 0, 0], [[9, 9, 0], [10, 9, 0], [9.5, 9 + S3 / 2, 0]]])
    quads = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    trias = np.array([[8, 9, 10]])
    g = per_group(pts, quads, trias, np.array([1, 2]), np.array([2]))
    assert sorted(g) == [1, 2]
    assert g[1]["n_elements"] == 1 and g[1]["eta_bar"] == pytest.approx(100.0)
    assert g[2]["n_quads"] == 1 and g[2]["n_trias"] == 1
    assert g[2]["eta_bar"] == pytest.approx(100 * 2 / 3)
    assert g[2]["tau"] == pytest.approx(50.0)
    assert all(type(k) is int for k in g)


# --------------------------------------------------------------------------
# score
# --------------------------------------------------------------------------
def _sample_mesh():
    pts, quads = grid(2, 1)  # nodes 0..5
    pts = np.vstack([pts, [[2.5, 0.5, 0.0], [0, 0, 1]]])  # 6: tria apex, 7: rod end
    trias = np.array([[4, 5, 6]])
    lines = np.array([[0, 2], [0, 7]])
    return meshio.Mesh(
        pts,
        [("quad", quads), ("triangle", trias), ("line", lines), ("vertex", np.array([[0]]))],
        cell_data={"gmsh:physical": [np.array([10, 20]), np.array([20]),
                                     np.array([30, 30]), np.array([40])]},
    )


def test_score_mesh_vtu_roundtrip(tmp_path):
    path = tmp_path / "sample.vtu"
    meshio.write(path, _sample_mesh())
    mesh = meshio.read(path)
    s = score_mesh(mesh)
    q = s["quality"]
    assert q["n_elements"] == 3 and q["n_quads"] == 2 and q["n_trias"] == 1
    assert q["tau"] == pytest.approx(100 * 2 / 3)
    assert q["eta_bar"] == pytest.approx(100.0)
    assert s["n_beams"] == 2
    c = s["conformity"]
    assert c["beams_off_shell_nodes"] == 1
    assert c["hanging_nodes"] == 0 and c["duplicate_nodes"] == 0 and c["unused_nodes"] == 0
    assert s["group_key"] == "gmsh:physical"
    assert sorted(s["groups"]) == [10, 20]
    assert s["groups"][20]["n_trias"] == 1
    # same through score_file
    sf = score_file(path)
    assert sf["file"] == str(path)
    assert sf["quality"] == q
    json.dumps(to_jsonable(sf))  # serialisable
    text = format_summary(sf)
    assert "eta_bar" in text and "hanging" in text and "tau" in text


def test_score_mesh_reduces_higher_order():
    pts, quads = grid(1, 1)
    mids = np.array([[0.5, 0, 0], [1, 0.5, 0], [0.5, 1, 0], [0, 0.5, 0]])
    pts = np.vstack([pts, mids])
    # grid(1,1) node order: 0 (0,0), 1 (0,1), 2 (1,0), 3 (1,1); quad is [0, 2, 3, 1]
    q8 = np.array([[0, 2, 3, 1, 4, 5, 6, 7]])
    s = score_mesh(meshio.Mesh(pts, [("quad8", q8)]))
    assert s["quality"]["n_quads"] == 1
    assert s["quality"]["eta_bar"] == pytest.approx(100.0)
    assert s["reduced_cells"] == {"quad8": 1}
    assert s["conformity"]["unused_nodes"] == 0  # mid nodes are not unused
    assert s["conformity"]["hanging_nodes"] == 0
    assert s["groups"] is None


def test_score_mesh_explicit_group_key():
    m = _sample_mesh()
    m.cell_data["plate"] = [np.array([1, 1]), np.array([2]), np.array([0, 0]), np.array([0])]
    s = score_mesh(m, group_key="plate")
    assert s["group_key"] == "plate" and sorted(s["groups"]) == [1, 2]
    s = score_mesh(m, group_key="nope")
    assert s["groups"] is None and s["warnings"]


def test_score_file_missing(tmp_path):
    path = tmp_path / "does_not_exist.msh"
    with pytest.raises(MeshReadError) as ei:
        score_file(path)
    msg = str(ei.value)
    assert str(path) in msg and "\n" not in msg
    assert isinstance(ei.value, ValueError)


def test_score_file_garbage(tmp_path):
    for name in ("garbage.vtu", "garbage.msh", "garbage.xyz"):
        path = tmp_path / name
        path.write_bytes(b"\x00\x01 this is not a mesh \xff\xfe\n" * 10)
        with pytest.raises(MeshReadError) as ei:
            score_file(path)
        assert str(path) in str(ei.value)
        assert "\n" not in str(ei.value)


def test_score_file_without_shells(tmp_path):
    path = tmp_path / "rods.vtu"
    meshio.write(path, meshio.Mesh(np.eye(3), [("line", np.array([[0, 1], [1, 2]]))]))
    with pytest.raises(MeshReadError, match="no shell elements"):
        score_file(path)


def test_format_summary_accepts_bare_quality_and_empty():
    text = format_summary(quality_summary(np.zeros((0, 3)), None, None))
    assert "eta_bar" in text and "-" in text


def test_metrics_is_pure():
    code = ("import sys, metrics; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('shipcad', 'mesher')]; "
            "assert not bad, bad")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env=env)


def test_per_group_equals_the_summary_of_each_group_alone_for_names_numbers_and_mixed_labels():
    rng = np.random.default_rng(4)
    pts, quads = grid(6, 5)
    pts = pts + np.column_stack([rng.normal(0, 0.1, (len(pts), 2)), np.zeros(len(pts))])
    trias = np.concatenate([quads[:6, [0, 1, 2]], quads[:6, [0, 2, 3]]])
    quads = quads[6:]
    names = np.array(["plate:2", "plate:10", "web:3"], dtype=object)
    for qg, tg in (
        (names[rng.integers(0, 3, len(quads))], names[rng.integers(0, 3, len(trias))]),
        (rng.integers(0, 4, len(quads)), rng.integers(0, 4, len(trias))),
        (np.array([None, 1] * (len(quads) // 2) + [None] * (len(quads) % 2), dtype=object),
         np.array([1] * len(trias), dtype=object)),
    ):
        groups = per_group(pts, quads, trias, qg, tg)
        for label, summary in groups.items():
            alone = quality_summary(pts, quads[[v == label for v in qg]], trias[[v == label for v in tg]])
            assert summary == alone, label
        assert list(groups) == sorted(groups, key=lambda v: (v is not None, str(type(v)), str(v))) \
            or list(groups) == sorted(groups)


def test_measuring_in_chunks_changes_no_figure(monkeypatch):
    from metrics import quality

    rng = np.random.default_rng(11)
    pts, quads = grid(20, 15)
    pts = pts + np.column_stack([rng.normal(0, 0.2, (len(pts), 2)), rng.normal(0, 0.05, len(pts))])
    trias = np.concatenate([quads[:40, [0, 1, 2]], quads[:40, [0, 2, 3]]])
    quads = quads[40:]
    whole = quality_summary(pts, quads, trias), quality.worst_elements(pts, quads, trias, n=5)
    monkeypatch.setattr(quality, "CHUNK", 7)
    assert (quality_summary(pts, quads, trias), quality.worst_elements(pts, quads, trias, n=5)) == whole


def test_one_measure_loads_neither_meshio_nor_the_scoring_of_files():
    """The repair asks metrics for quad_eta only: meshio (for reading mesh files) is
    loaded with the names that need it, not with the package."""
    code = ("import sys, metrics\n"
            "from metrics import quad_eta\n"
            "assert 'meshio' not in sys.modules and 'metrics.score' not in sys.modules, sorted(sys.modules)\n"
            "from metrics import score_file\n"
            "assert 'meshio' in sys.modules and callable(score_file)\n"
            "assert 'web_cross_sections' in dir(metrics) and set(metrics.__all__) <= set(dir(metrics))\n"
            "assert callable(metrics.conformity.shell_edges)\n"
            "try:\n    metrics.no_such_measure\nexcept AttributeError as exc:\n    print('refused', exc)\n")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "refused module 'metrics' has no attribute 'no_such_measure'" in result.stdout


def test_duplicate_elements_count_every_repeat_in_any_node_order():
    """Shells on the same nodes, in any order and any number of times, as np.unique over
    the sorted rows counts them."""
    rng = np.random.default_rng(5)
    nodes = rng.normal(size=(40, 3))
    quads = rng.integers(0, 40, (300, 4))
    repeats = quads[rng.integers(0, 300, 60)]
    quads = np.concatenate([quads, np.array([rng.permutation(r) for r in repeats])])
    trias = np.concatenate([rng.integers(0, 40, (200, 3)), [[1, 2, 3], [3, 1, 2], [2, 3, 1]]])
    want = sum(len(c) - len(np.unique(np.sort(c, axis=1), axis=0)) for c in (quads, trias))
    assert want >= 62
    assert check_conformity(nodes, quads, trias)["duplicate_elements"] == want
