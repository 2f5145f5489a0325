"""Web strips notched by an opening, meshed as one structured row (`notched_rows`).

Built from the double-bottom fixture: its floors have round holes (one row each side
of every hole) and its girders 600 x 400 rounded rectangles, whose straight sides run
across the strips and so stay free. Off by default: the default plan is checked too.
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
    assert len(mesh.trias) < len(default.trias)
