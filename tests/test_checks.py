"""The checks of a mesh against its manifest (mesher.checks), on meshes built by hand
so that the right answer is known: what a surveyor counts across a web's height."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from mesher import checks
from mesher.manifest import FaceEntry, Manifest, MeshSizes, Source, VertexEntry, WebStrip
from mesher.mesh import Group, ShellMesh

LENGTH, HEIGHT = 1200.0, 400.0


def _web(rows_per_strip=(1, 1, 1, 1), columns=12, hole_columns=()):
    """A web in the xz plane, 4 strips stacked in z (strip 1 at the bottom); each strip
    meshed as `rows` x `columns` quads; quads in `hole_columns` left out of the two
    middle strips (an opening)."""
    nodes, quads, qface = [], [], []
    index = {}

    def node(x, z):
        key = (round(x, 9), round(z, 9))
        if key not in index:
            index[key] = len(nodes)
            nodes.append((x, 0.0, z))
        return index[key]

    faces = []
    z0 = 0.0
    h = HEIGHT / 4
    for strip, rows in enumerate(rows_per_strip, start=1):
        for r in range(rows):
            za, zb = z0 + h * r / rows, z0 + h * (r + 1) / rows
            for c in range(columns):
                if strip in (2, 3) and c in hole_columns:
                    continue
                xa, xb = LENGTH * c / columns, LENGTH * (c + 1) / columns
                quads.append([node(xa, za), node(xb, za), node(xb, zb), node(xa, zb)])
                qface.append(strip)
        faces.append(FaceEntry(index=strip, sources=[Source("plate", 7)], role="web_strip", thickness=8.0,
                               target_size=100.0, order=strip - 1, area=LENGTH * h,
                               centroid=[LENGTH / 2, 0.0, z0 + h / 2], web=WebStrip(7, strip, 4)))
        z0 += h
    man = Manifest(units="mm", tolerance=2.0, sizes=MeshSizes(100.0, 10.0, 200.0, 4), faces=faces, edges=[],
                   vertices=[VertexEntry(index=1, xyz=[0.0, 0.0, 0.0], sources=[Source("response_point", 3)],
                                         roles=["response_point"])])
    q = np.array(quads, dtype=np.int64)
    mesh = ShellMesh(nodes=np.array(nodes, dtype=float), quads=q, trias=np.zeros((0, 3), np.int64),
                     beams=np.zeros((0, 2), np.int64), groups=[Group("plate", 7, 8.0)],
                     quad_group=np.zeros(len(q), np.int64), tria_group=np.zeros(0, np.int64),
                     beam_group=np.zeros(0, np.int64), point_nodes={3: 0},
                     quad_face=np.array(qface, np.int64), tria_face=np.zeros(0, np.int64))
    return mesh, man


def test_a_web_four_elements_across_everywhere():
    mesh, man = _web()
    cs = checks.web_cross_sections(mesh, man)
    assert cs["webs"] == 1 and cs["cross_sections"] == 9 and cs["exact"] == 9 and cs["webs_exact_everywhere"] == 1
    assert cs["histogram"] == {"4": 9} and cs["max_across"] == 4


def test_a_strip_of_two_rows_makes_five_across():
    mesh, man = _web(rows_per_strip=(1, 2, 1, 1))
    cs = checks.web_cross_sections(mesh, man)
    assert cs["histogram"] == {"5": 9} and cs["exact"] == 0 and cs["webs_exact_everywhere"] == 0
    assert cs["webs_off_rule"] == [{"web": 7, "counts": [5] * 9}]
    # the project's older measure is blind to it: no strip has an interior node... except the split one
    strips = checks.strips_one_across(mesh, man)
    assert strips["strips"] == 4 and strips["not_one_across"] == [2]


def test_cross_sections_through_an_opening_are_left_out():
    mesh, man = _web(hole_columns=(5, 6))  # x from 500 to 700: the 5th position (x = 600) passes through it
    cs = checks.web_cross_sections(mesh, man)
    assert cs["cross_sections"] == 8 and cs["exact"] == 8


def test_response_points_must_be_nodes_at_their_place():
    mesh, man = _web()
    assert checks.response_points(mesh, man) == {"total": 1, "not_nodes": []}
    mesh.point_nodes[3] = 5  # a node elsewhere
    assert checks.response_points(mesh, man)["not_nodes"] == [3]
    del mesh.point_nodes[3]
    assert checks.response_points(mesh, man)["not_nodes"] == [3]


def test_the_worst_elements_are_found_and_located():
    from mesher.stage import _worst_elements
    from metrics import worst_elements

    mesh, _ = _web()
    # a needle triangle beside the web: an angle of 0.06 deg, aspect ratio 1000
    k = len(mesh.nodes)
    mesh.nodes = np.vstack([mesh.nodes, [[0.0, 10.0, 0.0], [1000.0, 10.0, 0.0], [1000.0, 10.0, 1.0]]])
    mesh.trias = np.array([[k, k + 1, k + 2]], dtype=np.int64)
    mesh.tria_group = np.zeros(1, np.int64)
    mesh.tria_face = np.array([4], np.int64)
    worst = worst_elements(mesh.nodes, mesh.quads, mesh.trias, n=3)
    assert worst["by_angle"][0]["index"] == len(mesh.quads) and worst["by_angle"][0]["kind"] == "tria"
    assert worst["by_angle"][0]["min_angle_deg"] < 0.1 and worst["by_aspect"][0]["aspect_ratio"] > 500
    assert worst["by_angle"][1]["min_angle_deg"] == 90.0 or abs(worst["by_angle"][1]["min_angle_deg"] - 90) < 1e-9
    located = _worst_elements(mesh, n=2)["by_angle"][0]
    assert located["element"] == len(mesh.quads) + 1 and located["group"] == "plate:7" and located["face"] == 4
    assert located["centroid"] == [666.667, 10.0, 0.333]


def test_one_eta_for_face_outlines_and_elements():
    """The repair ranks faces by the eta the mesh is scored with (a concave outline is 0)."""
    from metrics import quad_eta
    from shipcad.geom import outline_eta

    rng = np.random.default_rng(7)
    for _ in range(50):
        corners = np.array([[0, 0, 0], [1000, 0, 0], [1000, 600, 0], [0, 600, 0]], float)
        corners[:, :2] += rng.normal(0, 80, (4, 2))
        assert outline_eta(corners) == quad_eta(corners, np.array([[0, 1, 2, 3]]))[0]
    assert outline_eta(np.array([[0, 0, 0], [2, 0, 0], [1, 0.2, 0], [0, 1, 0]], float)) == 0.0


def test_edges_below_the_tolerance_are_reported_with_place_and_plate():
    from mesher.manifest import EdgeEntry
    from shipcad.repair.short_edges import short_edge_warnings, short_edges

    _, man = _web()
    man.edges = [EdgeEntry(index=1, sources=[Source("plate", 36)], roles=["plate_boundary"], length=0.03,
                           midpoint=[6500.0, 2999.1, 8249.9]),
                 EdgeEntry(index=2, sources=[Source("plate", 7)], roles=["web_height"], length=100.0,
                           midpoint=[0.0, 0.0, 50.0], divisions=1),
                 EdgeEntry(index=3, sources=[Source("plate", 39)], roles=["opening"], length=1.5,
                           midpoint=[1.0, 2.0, 3.0])]
    found = short_edges(man, tolerance=2.0)
    assert [e["edge"] for e in found] == [1, 3]  # shortest first
    text = short_edge_warnings(found, 2.0)
    assert text[0].startswith("edge 1 (plate 36): 0.03 mm long, below the 2 mm tolerance, at (6500, 2999, 8250)")


# ------------------------------------------------- the vectorised checks against plain references
@pytest.fixture(scope="module")
def deck_mesh(repaired):
    """The deck panel fixture meshed in-process: (ShellMesh, Manifest)."""
    from mesher.run import mesh_folder
    from mesher.stage import read_manifest

    folder = repaired("deck_panel")
    return mesh_folder(folder).mesh, read_manifest(folder)


def _reference_divisions(mesh, manifest):
    """Each fixed BREP edge against every mesh edge, one at a time."""
    pairs = {tuple(sorted(p)) for e in (mesh.quads, mesh.trias) for i in range(e.shape[1])
             for p in e[:, [i, (i + 1) % e.shape[1]]].tolist()}
    pairs = np.array(sorted(pairs))
    mids = (mesh.nodes[pairs[:, 0]] + mesh.nodes[pairs[:, 1]]) / 2
    lengths = np.linalg.norm(mesh.nodes[pairs[:, 1]] - mesh.nodes[pairs[:, 0]], axis=1)
    bad = []
    fixed = [e for e in manifest.edges if e.divisions]
    for e in fixed:
        same = (np.abs(lengths - e.length) <= max(1e-3, 1e-4 * e.length)) & \
            (np.linalg.norm(mids - np.array(e.midpoint), axis=1) <= 1e-3 * e.length + 1e-6)
        near = np.all(np.abs(np.floor(mids) - np.floor(np.array(e.midpoint))) <= 1, axis=1)  # the 27 cells
        if int(np.count_nonzero(same & near)) != e.divisions:
            bad.append(e.index)
    return {"checked_edges": len(fixed), "violations": len(bad), "violating_edges": bad[:20]}


def _reference_strips(mesh, manifest):
    """Face by face: a strip is one element across if all its nodes are on its boundary."""
    ok, bad = 0, []
    for f in manifest.faces:
        if f.role != "web_strip" or f.embedded_edges or f.embedded_vertices:
            continue
        els = [e[faces == f.index] for e, faces in ((mesh.quads, mesh.quad_face), (mesh.trias, mesh.tria_face))]
        els = [e for e in els if len(e)]
        if not els:
            bad.append(f.index)
            continue
        edges = Counter(tuple(sorted((a, b))) for e in els for row in e.tolist()
                        for a, b in zip(row, row[1:] + row[:1]))
        boundary = {n for edge, uses in edges.items() if uses == 1 for n in edge}
        if {n for e in els for n in e.ravel().tolist()} - boundary:
            bad.append(f.index)
        else:
            ok += 1
    return {"strips": ok + len(bad), "one_across": ok, "not_one_across": bad[:20]}


def test_vectorised_divisions_and_strip_checks_equal_the_references(deck_mesh):
    mesh, manifest = deck_mesh
    assert checks.divisions(mesh, manifest) == _reference_divisions(mesh, manifest)
    assert checks.divisions(mesh, manifest)["checked_edges"] > 0
    assert checks.strips_one_across(mesh, manifest) == _reference_strips(mesh, manifest)
    # a strip face split in two rows is seen by both
    strip = next(f.index for f in manifest.faces if f.role == "web_strip" and not f.embedded_edges)
    broken = _with_interior_node(mesh, strip)
    assert strip in checks.strips_one_across(broken, manifest)["not_one_across"]
    assert checks.strips_one_across(broken, manifest) == _reference_strips(broken, manifest)


def _with_interior_node(mesh, face):
    """`mesh` with the first quad of `face` cut into four around a new centre node."""
    import copy

    out = copy.deepcopy(mesh)
    k = int(np.nonzero(out.quad_face == face)[0][0])
    a, b, c, d = out.quads[k]
    p = out.nodes[[a, b, c, d]]
    mids = [(p[i] + p[(i + 1) % 4]) / 2 for i in range(4)]
    n0 = len(out.nodes)
    out.nodes = np.vstack([out.nodes, mids, p.mean(axis=0)])
    ab, bc, cd, da, m = range(n0, n0 + 5)
    new = np.array([[a, ab, m, da], [ab, b, bc, m], [m, bc, c, cd], [da, m, cd, d]])
    out.quads = np.vstack([np.delete(out.quads, k, axis=0), new])
    for name in ("quad_face", "quad_group"):
        arr = getattr(out, name)
        setattr(out, name, np.concatenate([np.delete(arr, k), np.repeat(arr[k], 4)]))
    return out


def test_the_product_counts_a_fixture_as_shipcad_score_counts_it_in_any_element_order(deck_mesh):
    from metrics import web_cross_sections as mesh_only

    mesh, manifest = deck_mesh
    product = checks.web_cross_sections(mesh, manifest)
    assert product["cross_sections"] > 0
    web_of_plate = {s.id: f.web.web for f in manifest.faces if f.role == "web_strip" for s in f.sources}
    webs = sorted(set(web_of_plate.values()))
    number = np.array([webs.index(web_of_plate[g.id]) if g.id in web_of_plate else -1 for g in mesh.groups])
    order = np.random.default_rng(1).permutation(len(mesh.quads))
    found = mesh_only(mesh.nodes, mesh.quads[order], mesh.trias, number[mesh.quad_group][order],
                      number[mesh.tria_group], names=webs, rule=4)
    assert {k: v for k, v in found.items() if k not in ("per_web", "not_checked")} == product
