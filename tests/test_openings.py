"""Web strips notched by an opening: exact counts where the opening's straight side runs
across the strip (`notched_side_share`, on by default), and the opt-in one-row
structured layout (`notched_rows`).

Built from the double-bottom fixture: its floors have round holes of 500 mm and its
girders 600 x 400 rounded rectangles, whose 200 mm straight sides run across the strips.
"""
from __future__ import annotations

import numpy as np
import pytest

from mesher import checks
from mesher import manifest as manifest_io
from mesher.plan import PlanSettings, make_plan
from mesher.run import mesh_folder
from mesher.stage import opening_band

from conftest import FIXTURES

ROUND_HOLE_WEBS = set(range(28, 36))
ROUNDED_RECTANGLE_WEBS = {25, 26, 27}


@pytest.fixture(scope="module")
def double_bottom(tmp_path_factory):
    from shipcad.api import repair_file

    folder = tmp_path_factory.mktemp("double_bottom")
    repair_file(FIXTURES / "double_bottom.json", folder, force=True)
    return folder


@pytest.fixture(scope="module")
def topology(double_bottom):
    from mesher.engines.gmsh.match import match_entities, read_topology
    from mesher.engines.gmsh.session import Session, import_brep

    man = manifest_io.read(double_bottom / "manifest.json")
    with Session():
        import_brep(double_bottom / "geometry.brep")
        return man, read_topology(match_entities(man))


def notched_strips(man, topo) -> dict[int, int]:
    """Notched web strip face -> its web."""
    return {f.index: f.web.web for f in man.faces
            if f.role == "web_strip" and any("opening" in man.edge(e).roles for e in topo.face_edges[f.index])}


def test_round_holes_give_one_row_and_straight_sides_across_the_strip_stay_free(topology):
    man, topo = topology
    plan = make_plan(man, topo, PlanSettings(notched_rows=True))
    rows = {p.face: p for p in plan.structured}
    notched = notched_strips(man, topo)
    assert {notched[f] for f in notched} == ROUND_HOLE_WEBS | ROUNDED_RECTANGLE_WEBS
    for face, web in notched.items():
        if web in ROUNDED_RECTANGLE_WEBS:
            assert face not in rows, face
            continue
        patch = rows[face]
        inner, outer = patch.long_sides
        assert any("opening" in man.edge(e).roles for e in inner)
        assert not any("opening" in man.edge(e).roles for e in outer)
        assert sum(plan.divisions[e] for e in inner) == sum(plan.divisions[e] for e in outer)
        for side in patch.height_sides:  # one element across the strip
            assert len(side) == 1 and plan.divisions[side[0]] == 1
            assert "web_height" in man.edge(side[0]).roles
    # the opening's edges share what the far side leaves: the row is not refined to the detour's length
    for face in rows.keys() & notched.keys():
        inner, outer = rows[face].long_sides
        far = sum(man.edge(e).length for e in outer) / sum(plan.divisions[e] for e in outer)
        assert far >= 0.8 * plan.face_sizes[face], (face, far)


def test_off_by_default_the_notched_strips_are_left_free(topology):
    man, topo = topology
    plan = make_plan(man, topo)
    assert not set(notched_strips(man, topo)) & {p.face for p in plan.structured}


def opening_edges(man, topo, face) -> list[int]:
    return [e for e in topo.face_edges[face] if "opening" in man.edge(e).roles]


def test_strips_notched_by_a_straight_side_get_counts_that_close_the_row(topology):
    from mesher.plan.counts import FAN_SEGMENTS
    from mesher.plan.structured import notch_layout_of

    man, topo = topology
    plan = make_plan(man, topo)
    for face, web in notched_strips(man, topo).items():
        holes = opening_edges(man, topo, face)
        if web in ROUND_HOLE_WEBS:  # no straight side: the mesher's own counts
            assert not set(holes) & plan.divisions.keys(), face
            continue
        patch = notch_layout_of(man, topo, face)
        inner, outer = patch.long_sides
        assert set(inner) | set(outer) <= plan.divisions.keys(), face
        assert sum(plan.divisions[e] for e in inner) == sum(plan.divisions[e] for e in outer) + FAN_SEGMENTS
        assert all(plan.divisions[e] >= 1 for e in holes)
        boundary = sum(plan.divisions.get(e, 1) for e in topo.face_edges[face])
        assert boundary % 2 == 0, face  # a face paved with quads has an even boundary
    off = make_plan(man, topo, PlanSettings(notched_side_share=3.0))
    assert not {e for f in notched_strips(man, topo) for e in opening_edges(man, topo, f)} & off.divisions.keys()


def test_the_counts_take_triangles_and_stretched_quads_off_the_girders(double_bottom):
    from metrics.elements import element_quality

    man = manifest_io.read(double_bottom / "manifest.json")
    girder_faces = [f.index for f in man.faces if f.role == "web_strip" and f.web.web in ROUNDED_RECTANGLE_WEBS]

    def girder_figures(mesh):
        q = element_quality(mesh.nodes, mesh.quads, mesh.trias)
        on_quads = np.isin(mesh.quad_face, girder_faces)
        irregular = (q["aspect_ratio"][:len(mesh.quads)] > 3) | (q["max_angle_deg"][:len(mesh.quads)] > 170)
        return int(np.isin(mesh.tria_face, girder_faces).sum()), int((irregular & on_quads).sum())

    counted = mesh_folder(double_bottom, jobs=1).mesh
    left = mesh_folder(double_bottom, extra={"notched_side_share": 3.0}, jobs=1).mesh
    trias, irregular = girder_figures(counted)
    trias_before, irregular_before = girder_figures(left)
    assert trias < trias_before and irregular < irregular_before, (trias, trias_before, irregular, irregular_before)
    outside = checks.web_cross_sections(counted, man, band=opening_band(counted, man))
    assert outside["cross_sections"] > 0 and outside["exact"] == outside["cross_sections"]
    assert np.array_equal(counted.quads, mesh_folder(double_bottom, jobs=2).mesh.quads)  # whatever --jobs is


def test_the_rows_mesh_without_triangles_and_keep_four_elements_across(double_bottom):
    man = manifest_io.read(double_bottom / "manifest.json")
    result = mesh_folder(double_bottom, extra={"notched_rows": True}, jobs=1)
    mesh = result.mesh
    round_faces = [f.index for f in man.faces if f.role == "web_strip" and f.web.web in ROUND_HOLE_WEBS]
    assert not np.isin(mesh.tria_face, round_faces).any()
    on_round = np.isin(mesh.quad_face, round_faces)
    assert on_round.sum() > 0
    outside = checks.web_cross_sections(mesh, man, band=opening_band(mesh, man))
    assert outside["cross_sections"] > 0 and outside["exact"] == outside["cross_sections"]
    default = mesh_folder(double_bottom, jobs=1).mesh
    assert np.isin(default.tria_face, round_faces).sum() > 0  # what the rows remove
