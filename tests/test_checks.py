"""The checks of a mesh against its manifest (mesher.checks), on meshes built by hand
so that the right answer is known: what a surveyor counts across a web's height."""
from __future__ import annotations

import numpy as np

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
