"""Notched web strips whose ligament runs along a straight side of the opening: exact counts
only where the far side puts a node just outside each end of the ligament
(`aligned_notches_only`), and far sides raised to such a count where no free face shares
it (`align_ligaments`).

deck_panel's 400 x 150 holes sit in strips of 108 mm, 33 mm from the far side, which has
7 segments of 86 mm: the ends of the hole's 300 mm straight side are 21 mm past a node.
Given exact counts there, the quad from the far side to the end took 167.7 degrees. With
the far sides left as they are (`align_ligaments` off) they keep 7 and the strips keep the
mesher's counts. Since the half-flanges are cut at the webs' virtual stiffeners (their
pieces structured, no longer free), two of web 7's far sides are raised to 8; the third
still runs on into a free face. grid_4x4 has the same holes, but its far sides can take
8 segments, which put nodes at the ends.
"""
from __future__ import annotations

import numpy as np
import pytest

from mesher import manifest as manifest_io
from mesher.plan import make_plan
from mesher.plan.make import gets_exact_counts
from mesher.plan.settings import PlanSettings
from mesher.plan.sizes import aligned_count, ligament_aligned, ligament_ends
from mesher.plan.structured import notch_layout_of
from mesher.run import mesh_folder

from conftest import FIXTURES


def test_a_node_must_lie_within_a_ligament_height_outside_each_end():
    ends = [(150.0, 1), (450.0, -1)]  # the ligament runs from 150 to 450 along a 600 mm far side
    assert not ligament_aligned(600.0, 7, 33.0, ends)  # nodes at 86 and 171: 21 mm inside
    assert ligament_aligned(600.0, 8, 33.0, ends)  # nodes at 150 and 450: at the ends
    assert ligament_aligned(600.0, 9, 33.0, ends)  # 133 and 467: 17 mm outside
    assert not ligament_aligned(600.0, 6, 33.0, ends)  # 100 and 200: 50 mm outside, 150 inside
    assert aligned_count(600.0, 7, 33.0, ends) == 8
    assert aligned_count(600.0, 7, 33.0, ends, tries=0) == 7  # none found: the count it had
    # a node exactly at 45 degrees from the end (double_bottom: 1200 mm in 8, ligament 100)
    assert ligament_aligned(1200.0, 8, 100.0, [(400.0, 1), (799.999, -1)])


def _repaired(tmp_path_factory, name):
    from shipcad.api import repair_file

    folder = tmp_path_factory.mktemp(name)
    repair_file(FIXTURES / f"{name}.json", folder, force=True)
    return folder


def _topology(folder):
    from mesher.engines.gmsh.match import match_entities, read_topology
    from mesher.engines.gmsh.session import Session, import_brep

    man = manifest_io.read(folder / "manifest.json")
    with Session():
        import_brep(folder / "geometry.brep")
        return man, read_topology(match_entities(man))


def _straight_ligament_strips(man, topo) -> dict[int, dict]:
    """Notched strip face -> its far edges' (height, ends) where a straight side of the
    opening runs along them."""
    out = {}
    for f in man.faces:
        if f.role == "web_strip" and notch_layout_of(man, topo, f.index) is not None:
            ends = ligament_ends(man, topo, f.index)
            if ends:
                out[f.index] = ends
    return out


def _worst_angles(mesh, faces) -> tuple[float, float]:
    from metrics.elements import element_quality

    q = element_quality(mesh.nodes, mesh.quads, mesh.trias)
    on = np.isin(mesh.quad_face, list(faces))
    n = len(mesh.quads)
    return float(q["min_angle_deg"][:n][on].min()), float(q["max_angle_deg"][:n][on].max())


@pytest.fixture(scope="module")
def deck_panel(tmp_path_factory):
    return _repaired(tmp_path_factory, "deck_panel")


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    return _repaired(tmp_path_factory, "grid_4x4")


def test_strips_whose_far_side_misses_the_ligament_ends_keep_the_mesher_counts(deck_panel):
    man, topo = _topology(deck_panel)
    strips = _straight_ligament_strips(man, topo)

    def misses_of(plan):
        misses = {}
        for face, ends in strips.items():
            for e, (height, at) in ends.items():
                count = plan.divisions.get(e)
                if count is not None and not ligament_aligned(man.edge(e).length, count, height, at):
                    misses[face] = e
        return misses

    assert len(misses_of(make_plan(man, topo))) == 1  # web 7's strip whose far side runs on into a free face
    plan = make_plan(man, topo, PlanSettings(align_ligaments=False))
    misses = misses_of(plan)
    assert len(misses) >= 3, misses  # web 7's strips, their far sides left at 7
    for face in misses:
        opening = [e for e in topo.face_edges[face] if "opening" in man.edge(e).roles]
        assert not set(opening) & plan.divisions.keys(), face
    unguarded = make_plan(man, topo, PlanSettings(aligned_notches_only=False, align_ligaments=False))
    assert any(set(e for e in topo.face_edges[f] if "opening" in man.edge(e).roles) & unguarded.divisions.keys()
               for f in misses)


def test_without_the_rule_those_strips_get_quads_of_nearly_170_degrees(deck_panel):
    man, topo = _topology(deck_panel)
    strips = _straight_ligament_strips(man, topo)
    plan = make_plan(man, topo, PlanSettings(align_ligaments=False))  # far sides left at 7
    missed = [f for f, ends in strips.items()
              if any(plan.divisions.get(e) and not ligament_aligned(man.edge(e).length, plan.divisions[e], h, at)
                     for e, (h, at) in ends.items())]
    kept = {"align_ligaments": False}
    _, worst_guarded = _worst_angles(mesh_folder(deck_panel, jobs=1, extra=kept).mesh, missed)
    _, worst_unguarded = _worst_angles(mesh_folder(deck_panel, jobs=1, extra={**kept, "aligned_notches_only": False}).mesh,
                                       missed)
    assert worst_unguarded > 160.0, worst_unguarded
    assert worst_guarded < 150.0, worst_guarded


def test_far_sides_that_no_free_face_shares_are_raised_until_aligned(grid):
    man, topo = _topology(grid)
    strips = _straight_ligament_strips(man, topo)
    plan = make_plan(man, topo)
    plain = make_plan(man, topo, PlanSettings(align_ligaments=False))

    def aligned(p):
        return sum(1 for ends in strips.values() for e, (h, at) in ends.items()
                   if p.divisions.get(e) and ligament_aligned(man.edge(e).length, p.divisions[e], h, at))

    assert aligned(plan) > aligned(plain)
    assert aligned(plan) == sum(len(ends) for ends in strips.values())
    steep = [f for f in strips
             if gets_exact_counts(man, topo, notch_layout_of(man, topo, f), PlanSettings()) is not None]
    assert steep
    for face in steep:  # the 400 x 150 holes' strips: exact counts round the hole, closing the row
        opening = [e for e in topo.face_edges[face] if "opening" in man.edge(e).roles]
        assert set(opening) <= plan.divisions.keys(), face
        assert not set(opening) & plain.divisions.keys(), face


def test_aligned_rows_mesh_their_strips_with_every_quad_within_45_to_135_degrees(grid):
    man, topo = _topology(grid)
    strips = set(_straight_ligament_strips(man, topo))
    aligned = mesh_folder(grid, jobs=1).mesh
    plain = mesh_folder(grid, jobs=1, extra={"align_ligaments": False}).mesh
    low, high = _worst_angles(aligned, strips)
    assert low >= 45.0 and high <= 135.0 + 1e-6, (low, high)
    plain_low, plain_high = _worst_angles(plain, strips)
    assert plain_low < 45.0 or plain_high > 135.0 + 1e-6  # what the raised counts mend
    assert np.isin(aligned.tria_face, list(strips)).sum() < np.isin(plain.tria_face, list(strips)).sum()
