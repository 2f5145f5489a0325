"""The engine-independent meshing plan (mesher/plan) on small hand-made manifests (no
gmsh), the shared mesh builder, the typed gmsh settings, and the gmsh adapter's
output pinned to the mesh made before the plan existed."""
from __future__ import annotations

import ast
import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mesher.build import RawMesh, build_mesh
from mesher.engines.base import MeshingError, SettingsError
from mesher.engines.gmsh.settings import PP, QQS, GmshSettings
from mesher.manifest import EdgeEntry, FaceEntry, Manifest, MeshSizes, Source, VertexEntry, WebStrip
from mesher.plan import CountProblem, Patch, PlanSettings, Topology, face_layout, make_plan, solve_counts

ROOT = Path(__file__).resolve().parents[1]


# --- small manifests built by hand: straight edges, faces as vertex loops ---------------------

def _manifest(points, faces, target=100.0, edge_props=None, face_props=None):
    """points: xyz per vertex (1-based in order); faces: vertex loops. Edges are the
    loops' segments, numbered in order of first appearance. edge_props: {(a, b): dict}
    of EdgeEntry fields; face_props: {face index: dict} of FaceEntry fields."""
    pts = [np.asarray(p, dtype=float) for p in points]
    edge_of: dict[frozenset, int] = {}
    ends: dict[int, tuple[int, int]] = {}
    face_edges: dict[int, list[int]] = {}
    for fi, loop in enumerate(faces, start=1):
        face_edges[fi] = []
        for a, b in zip(loop, loop[1:] + loop[:1]):
            key = frozenset((a, b))
            if key not in edge_of:
                edge_of[key] = len(edge_of) + 1
                ends[edge_of[key]] = (a, b)
            face_edges[fi].append(edge_of[key])
    edges = []
    tangents = {}
    for key, ei in sorted(edge_of.items(), key=lambda kv: kv[1]):
        a, b = ends[ei]
        d = pts[b - 1] - pts[a - 1]
        length = float(np.linalg.norm(d))
        tangents[ei] = (d / length, d / length)
        props = dict((edge_props or {}).get((a, b), (edge_props or {}).get((b, a), {})))
        edges.append(EdgeEntry(index=ei, sources=[], roles=props.pop("roles", ["plate_boundary"]), length=length,
                               midpoint=list(0.5 * (pts[a - 1] + pts[b - 1])), **props))
    face_entries = []
    for fi, loop in enumerate(faces, start=1):
        poly = np.array([pts[v - 1] for v in loop])
        area = 0.5 * float(np.linalg.norm(sum(np.cross(poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly)))))
        props = {"role": "regular", "eta": 1.0 if len(loop) == 4 else None, **(face_props or {}).get(fi, {})}
        face_entries.append(FaceEntry(index=fi, sources=[Source("plate", fi)], thickness=10.0, target_size=target,
                                      order=len(faces) - fi, area=area, centroid=list(poly.mean(axis=0)), **props))
    vertices = [VertexEntry(index=i, xyz=list(p)) for i, p in enumerate(pts, start=1)]
    man = Manifest(units="mm", tolerance=1.0, sizes=MeshSizes(target, target / 10, target * 10),
                   faces=face_entries, edges=edges, vertices=vertices)
    topo = Topology(face_edges=face_edges, edge_vertices=dict(ends), edge_tangents=tangents)
    return man, topo, edge_of


HEIGHT = {"roles": ["web_height"], "divisions": 1}


def _strip_and_plate():
    """A web strip 1000 x 100 (face 1) under a plate 1000 x 500 (face 2) whose top side is
    three collinear edges of 150, 150 and 700 (natural counts 2 + 2 + 7 = 11 against 10
    below). Vertices: strip 1-2-3-4, plate top 5-6-7-8 (6, 7 on the top side)."""
    points = [(0, 0, 0), (1000, 0, 0), (1000, 100, 0), (0, 100, 0),
              (1000, 600, 0), (850, 600, 0), (700, 600, 0), (0, 600, 0)]
    faces = [[1, 2, 3, 4], [4, 3, 5, 6, 7, 8]]
    return _manifest(points, faces, edge_props={(2, 3): HEIGHT, (4, 1): HEIGHT},
                     face_props={1: {"role": "web_strip", "web": WebStrip(1, 1, 1)}})


def test_plan_structures_strip_and_plate_with_equal_opposite_sides():
    man, topo, edge = _strip_and_plate()
    plan = make_plan(man, topo, PlanSettings(size_rule=1.0, width_fraction=0))
    assert [p.face for p in plan.structured] == [1, 2]
    assert plan.algorithm == {1: "structured", 2: "structured"}
    for patch in plan.structured:
        for a, b in patch.opposite_pairs():
            assert sum(plan.divisions[e] for e in a) == sum(plan.divisions[e] for e in b), patch
    # the web rule: across the strip exactly its divisions
    assert plan.divisions[edge[frozenset((2, 3))]] == 1 and plan.divisions[edge[frozenset((4, 1))]] == 1
    # the plate's three top edges need 11 segments: the single edge below (shared with the
    # strip) and, through the strip, the strip's bottom edge are raised to 11 with it
    top = [edge[frozenset(k)] for k in ((5, 6), (6, 7), (7, 8))]
    assert sum(plan.divisions[e] for e in top) == 11
    assert plan.divisions[edge[frozenset((4, 3))]] == 11 == plan.divisions[edge[frozenset((1, 2))]]
    # the strip's long sides are its long sides, its corners manifest vertex indices
    strip = plan.structured[0]
    assert {frozenset(s) for s in strip.height_sides} == {frozenset([edge[frozenset((2, 3))]]),
                                                           frozenset([edge[frozenset((4, 1))]])}
    assert sorted(strip.corners) == [1, 2, 3, 4]
    assert sorted(plan.structured[1].corners) == [3, 4, 5, 8]  # 6 and 7 are no corners
    assert plan.stats["faces_structured"] == 2 and plan.stats["web_strips_structured"] == 1
    assert plan.order == [2, 1]  # the manifest's meshing order


def test_plan_sizes_and_source():
    man, topo, _ = _strip_and_plate()
    plan = make_plan(man, topo, PlanSettings(width_fraction=0))
    assert plan.size == pytest.approx(115.0) and plan.size_source == "manifest target x 1.15"
    # the strip: min(h, strip_aspect x its height 100); the plate: its target scaled like h
    assert plan.face_sizes == {1: pytest.approx(115.0), 2: pytest.approx(115.0)}
    assert make_plan(man, topo, PlanSettings(strip_aspect=0.5, width_fraction=0)).face_sizes[1] == pytest.approx(50.0)
    # a vertex gets the smallest size of the faces around it
    plan = make_plan(man, topo, PlanSettings(strip_aspect=0.5, width_fraction=0))
    assert plan.vertex_sizes[1] == pytest.approx(50.0) and plan.vertex_sizes[8] == pytest.approx(115.0)
    assert plan.vertex_sizes[3] == pytest.approx(50.0)  # on both faces
    # the caller's size wins; the typical-width cap: 0.3 x 2 area / perimeter of the plate
    assert make_plan(man, topo, size=40.0).size_source == "option"
    capped = make_plan(man, topo)
    assert capped.size == pytest.approx(0.3 * 2 * 500_000 / 3000)
    assert "capped at 0.3 x typical plate width" in capped.size_source


def test_plan_leaves_embedded_poor_and_three_sided_faces_unstructured():
    points = [(0, 0, 0), (1000, 0, 0), (1000, 1000, 0), (0, 1000, 0), (2000, 0, 0), (500, 500, 0),
              (3000, 0, 0), (3000, 1000, 0), (2000, 1000, 0)]
    faces = [[1, 2, 3, 4], [2, 5, 3], [5, 7, 8, 9]]
    man, topo, _ = _manifest(points, faces, face_props={1: {"embedded_vertices": [6]}, 3: {"eta": 0.5}})
    plan = make_plan(man, topo, PlanSettings(width_fraction=0))
    assert plan.structured == []
    assert plan.embedded_vertices == {1: [6]} and plan.embedded_edges == {}
    assert plan.algorithm == {1: "free", 2: "skewed", 3: "skewed"}
    assert plan.vertex_sizes[6] == pytest.approx(plan.face_sizes[1])
    # a lower structured_min_eta lets the poor quad be structured; "none" structures nothing
    assert [p.face for p in make_plan(man, topo, PlanSettings(structured_min_eta=0.4)).structured] == [3]
    assert make_plan(man, topo, PlanSettings(structured_min_eta=0.4, transfinite="none")).structured == []


def test_embedded_edge_on_the_boundary_is_a_note_not_an_embedding():
    man, topo, edge = _strip_and_plate()
    man.faces[1].embedded_edges = [edge[frozenset((4, 3))]]
    plan = make_plan(man, topo)
    assert plan.embedded_edges == {}
    assert plan.notes == ["face 2: 1 embedded edge(s) are already on its boundary; not embedded again"]


def test_face_layout_finds_corners_by_turning_angle():
    # an L-shaped hexagon has 6 corners: no patch; a quad with a kink of 20 deg: still 4
    points = [(0, 0, 0), (2, 0, 0), (2, 1, 0), (1, 1, 0), (1, 2, 0), (0, 2, 0)]
    man, topo, _ = _manifest(points, [[1, 2, 3, 4, 5, 6]])
    assert face_layout(man, topo, 1) is None
    kink = (500, -np.tan(np.radians(10)) * 500, 0)
    man, topo, _ = _manifest([(0, 0, 0), kink, (1000, 0, 0), (1000, 800, 0), (0, 800, 0)], [[1, 2, 3, 4, 5]])
    patch = face_layout(man, topo, 1)
    assert patch is not None and sorted(patch.corners) == [1, 3, 4, 5]
    assert face_layout(man, topo, 1, corner_angle=5.0) is None  # now the kink is a fifth corner


def test_boundary_cycle_walks_one_loop_and_refuses_the_rest():
    from mesher.plan.structured import boundary_cycle

    ends = {1: (1, 2), 2: (3, 2), 3: (3, 4), 4: (4, 1), 5: (2, 5), 6: (5, 1), 7: (6, 6)}
    # edge 2 is walked backwards: (edge, from, to) follows the loop, not the edge
    assert boundary_cycle([1, 2, 3, 4], ends) == [(1, 1, 2), (2, 2, 3), (3, 3, 4), (4, 4, 1)]
    assert boundary_cycle([1, 2, 3, 4, 5, 6], ends) is None  # vertices 1 and 2 meet 3 edges
    assert boundary_cycle([1, 5, 6, 3], ends) is None  # a loop (1, 5, 6) and a stray edge
    assert boundary_cycle([1, 1, 5, 6], ends) is None  # an edge listed twice
    assert boundary_cycle([1, 7, 5, 6], ends) is None  # a closed edge
    assert boundary_cycle([1, 5], ends) is None


def _corner_aspect_by_pairs(patch, counts, length):
    """corner_aspect's definition, every pair of corner element edges (along, across)."""
    def steps(sides):
        return [length[e] / max(counts[e], 1) for side in sides for e in (side[0], side[-1])]

    worst = 1.0
    for ea in steps(patch.long_sides):
        for eb in steps(patch.height_sides):
            if min(ea, eb) > 0:
                worst = max(worst, max(ea, eb) / min(ea, eb))
    return worst


def _side_offset_by_arrays(a, b, counts, length):
    """side_offset's definition, on arrays of the nodes' places."""
    def places(side):
        pos = np.concatenate([[0.0]] + [sum(length[x] for x in side[:i]) + length[e] / counts[e]
                                         * np.arange(1, counts[e] + 1) for i, e in enumerate(side)])
        return pos / pos[-1]
    fa, fb = places(a), 1.0 - places(b)[::-1]
    if len(fa) != len(fb):
        return np.inf
    return float(np.max(np.abs(fa - fb))) * 0.5 * (sum(length[e] for e in a) + sum(length[e] for e in b))


def test_corner_aspect_and_side_offset_match_their_definitions():
    from mesher.plan.counts import corner_aspect, side_offset

    rng = np.random.default_rng(7)
    for _ in range(300):
        sides = [tuple(int(x) for x in rng.choice(np.arange(1, 30), size=rng.integers(1, 4), replace=False))
                 for _ in range(4)]
        edges = {e for side in sides for e in side}
        length = {e: float(rng.choice([0.0, 1.0, 37.5, 250.0, 1000.0])) if rng.random() < 0.1
                  else float(rng.uniform(1, 2000)) for e in edges}
        counts = {e: int(rng.integers(0, 9)) for e in edges}
        patch = Patch(face=1, corners=(1, 2, 3, 4), long_sides=(sides[0], sides[2]), height_sides=(sides[1], sides[3]))
        assert corner_aspect(patch, counts, length) == pytest.approx(_corner_aspect_by_pairs(patch, counts, length),
                                                                     rel=1e-12)
        for e in edges:
            counts[e] = max(counts[e], 1)
            length[e] = max(length[e], 1.0)
        a, b = sides[0], sides[2]
        assert side_offset(a, b, counts, length) == pytest.approx(_side_offset_by_arrays(a, b, counts, length),
                                                                  rel=1e-9, abs=1e-9)


def test_topology_works_out_each_thing_once():
    points = [(0, 0, 0), (1000, 0, 0), (1000, 800, 0), (0, 800, 0)]
    man, topo, _ = _manifest(points, [[1, 2, 3, 4]])
    made = []
    assert topo.once("thing", 1, lambda: made.append(1) or "first") == "first"
    assert topo.once("thing", 1, lambda: made.append(2) or "second") == "first"
    assert topo.once("thing", 2, lambda: made.append(3) or "other") == "other"
    assert made == [1, 3]
    topo.forget_worked_out()
    assert topo.once("thing", 1, lambda: made.append(4) or "again") == "again" and made == [1, 3, 4]
    tangents = topo.tangent_tuples()
    assert all(isinstance(x, float) for t in tangents.values() for end in t for x in end)
    assert tangents[1][0] == tuple(np.asarray(topo.edge_tangents[1][0], dtype=float).tolist())
    assert topo == Topology(face_edges=topo.face_edges, edge_vertices=topo.edge_vertices,
                            edge_tangents=topo.edge_tangents)  # what is worked out is no part of it


def test_solve_counts_ties_opposite_sides_and_keeps_fixed_counts():
    patch = Patch(face=7, corners=(1, 2, 3, 4), long_sides=((1,), (3, 4)), height_sides=((2,), (5,)))
    problem = CountProblem(patches=[patch], fixed={2: 3}, natural={1: 10.0, 3: 4.4, 4: 4.4, 2: 1.0, 5: 1.0},
                           length={1: 1000.0, 2: 100.0, 3: 500.0, 4: 500.0, 5: 100.0})
    sol = solve_counts(problem)
    assert sol.ok == {7: True} and sol.culprits == []
    assert sol.counts[2] == sol.counts[5] == 3  # the fixed count carried to the opposite side
    assert sol.counts[1] == sol.counts[3] + sol.counts[4] == 10


def test_solve_counts_names_the_patch_that_inflates_a_class():
    # opposite sides 1 | 3+4 with 3 and 4 fixed at 20 each: edge 1 would need 40 against a natural 10
    patch = Patch(face=3, corners=(1, 2, 3, 4), long_sides=((1,), (3, 4)), height_sides=((2,), (5,)))
    problem = CountProblem(patches=[patch], fixed={3: 20, 4: 20}, natural={1: 10.0, 2: 1.0, 5: 1.0},
                           length={1: 1000.0, 2: 100.0, 3: 500.0, 4: 500.0, 5: 100.0})
    assert solve_counts(problem).culprits == [(3, "inflation")]


def test_plan_drops_a_patch_the_solver_cannot_keep():
    # the plate's top edges are fixed at 30 + 30: the strip's long sides would be inflated to 60
    man, topo, edge = _strip_and_plate()
    for k in ((5, 6), (6, 7)):
        man.edge(edge[frozenset(k)]).divisions = 30
    plan = make_plan(man, topo, PlanSettings(size_rule=1.0, width_fraction=0))
    assert plan.stats["structured_dropped"] == [2] and plan.stats["structured_dropped_why"] == {2: "inflation"}
    assert [p.face for p in plan.structured] == [1]
    assert plan.divisions[edge[frozenset((5, 6))]] == 30  # the manifest's rule is kept anyway


def test_plan_is_engine_independent():
    """No module of mesher.plan (nor the builder) imports gmsh, and a plan is made
    with gmsh unimportable."""
    for path in sorted((ROOT / "mesher" / "plan").glob("*.py")) + [ROOT / "mesher" / "build.py"]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                assert not any("gmsh" in n for n in names), f"{path.name} imports {names}"
    code = ("import sys; sys.modules['gmsh'] = None\n"
            "sys.path.insert(0, 'tests')\n"
            "from test_plan import _strip_and_plate\n"
            "from mesher.plan import make_plan\n"
            "man, topo, _ = _strip_and_plate()\n"
            "print(len(make_plan(man, topo).structured))\n")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "2"


# --- the shared builder ---------------------------------------------------------------------

def test_build_mesh_numbers_orients_and_groups():
    man, _, _ = _strip_and_plate()
    man.vertices[0].sources = [Source("response_point", 9)]
    # engine node ids 10..60 (unused 99 dropped), listed out of order
    ids = np.array([60, 10, 99, 30, 20, 50, 40])
    xyz = {10: (0, 0, 0), 20: (500, 0, 0), 30: (1000, 0, 0), 40: (0, 100, 0), 50: (500, 100, 0),
           60: (1000, 100, 0), 99: (5, 5, 5)}
    raw = RawMesh(node_ids=ids, coords=np.array([xyz[i] for i in ids], dtype=float),
                  quads=[(1, np.array([[10, 20, 50, 40], [20, 50, 60, 30]]))],  # the second clockwise
                  points={9: 10})
    mesh = build_mesh(man, raw, lambda face, pts: np.tile([0.0, 0.0, 1.0], (len(pts), 1)))
    assert mesh.nodes.tolist() == [list(map(float, xyz[i])) for i in (10, 20, 30, 40, 50, 60)]
    assert mesh.quads.tolist() == [[0, 1, 4, 3], [2, 5, 4, 1]]
    for quad in mesh.quads:
        p = mesh.nodes[quad]
        assert np.cross(p[2] - p[0], p[3] - p[1])[2] > 0  # counter-clockwise about +z
    assert mesh.point_nodes == {9: 0}
    assert [g.name for g in mesh.groups] == ["plate:1", "plate:2"]
    assert mesh.quad_group.tolist() == [0, 0] and mesh.quad_face.tolist() == [1, 1]


# --- typed gmsh settings --------------------------------------------------------------------

def test_gmsh_settings_defaults_once_and_unknown_names_refused():
    assert PP.plan.structured_min_eta == PlanSettings().structured_min_eta == 0.8
    assert QQS.plan == PP.plan and QQS.options["Mesh.Algorithm"] == 11 and QQS.algorithm_free is None
    s = PP.with_extra({"Mesh.Smoothing": 5, "transfinite": "strips", "algorithm_web": 6, "optimize": ["Laplace2D"]})
    assert s.overrides == {"Mesh.Smoothing": 5} and s.plan.transfinite == "strips"
    assert s.algorithm_for("web") == 6 and s.optimize == ("Laplace2D",)
    assert PP.algorithm_for("skewed") == 8 and PP.algorithm_for("structured") is None
    assert QQS.algorithm_for("free") is None
    with pytest.raises(SettingsError, match="unknown gmsh setting 'strcutured_min_eta'"):
        PP.with_extra({"strcutured_min_eta": 0.5})
    with pytest.raises(SettingsError, match="transfinite='some'"):
        PP.with_extra({"transfinite": "some"})
    with pytest.raises(SettingsError, match="skew_limit='wide' must be a number"):
        PP.with_extra({"skew_limit": "wide"})
    # above PP_FACE_LIMIT faces PP gives way to Frontal-Delaunay unless the caller chose
    opts, notes = PP.gmsh_options(5000)
    assert opts["Mesh.Algorithm"] == 8 and "5000 faces" in notes[0]
    assert PP.with_extra({"Mesh.Algorithm": 9}).gmsh_options(5000) == ({**PP.options}, [])
    assert isinstance(GmshSettings(), GmshSettings)


def test_unknown_setting_refused_before_meshing(tmp_path):
    from mesher.run import mesh_folder

    (tmp_path / "geometry.brep").write_text("not read")
    man, _, _ = _strip_and_plate()
    (tmp_path / "manifest.json").write_text(man.dumps())
    with pytest.raises(MeshingError, match="unknown gmsh setting 'bogus'"):
        mesh_folder(tmp_path, extra={"bogus": 1})


# --- the gmsh adapter's output is pinned ------------------------------------------------

DECK_PANEL_MSH_SHA256 = "4fa62f250b3885951d2358e4420f40d27c4953306958f2590c66977a22b93aa1"
"""sha256 of fixtures/deck_panel.json's mesh.msh (gmsh-pp, gmsh 4.15, all faces at once,
no ligament rule). Made before the meshing plan (commit 8c871d7) it was 3393053c...; the
plan changed no byte of it. Taken again on 2026-12-14 after two intended changes: the
consistent normals (issue 11) reversed the node order of the two half-flanges whose
corner loops ran the other way, and the repair cuts a web where a rod crosses its foot
(the same counts). Taken again when the half-flanges were cut at the virtual stiffeners
beside the webs' openings (a7a63b25...: 2484 nodes, 2313 quads, 36 triangles): the six
triangles on plates 5, 6, 8 and 9 are gone, every other face keeps its triangle count."""


def test_gmsh_pp_mesh_is_the_pre_plan_mesh(tmp_path):
    from shipcad.api import repair_file

    from mesher.export import write
    from mesher.run import mesh_folder

    repair_file(ROOT / "fixtures" / "deck_panel.json", tmp_path / "repaired", force=True)
    # all faces at once, no ligament rule (mesher.plan.settings.ligament_aspect) and no
    # relocation of inner nodes (mesher.relocate), as then
    result = mesh_folder(tmp_path / "repaired", extra={"grouped": 0, "ligament_aspect": 0, "relocate": "none"})
    write(result.mesh, tmp_path / "mesh.msh")
    digest = hashlib.sha256((tmp_path / "mesh.msh").read_bytes()).hexdigest()
    # the pre-plan counts first, so that a failure says how far off it is
    assert (len(result.mesh.nodes), len(result.mesh.quads), len(result.mesh.trias)) == (2478, 2313, 30)
    assert digest == DECK_PANEL_MSH_SHA256
