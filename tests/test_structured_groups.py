"""Structured (transfinite) faces are meshed in face groups of their own, where gmsh's
Packing of Parallelograms is not the global algorithm: PP built its background mesh and
cross fields for them and then moved their nodes with its quad patterns (G1: 400 nodes,
up to 68 mm, the same elements), which lost quality (`groups.face_groups`,
`generate.generate_group_2d`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import metrics
from mesher import manifest as manifest_mod
from mesher.engines.gmsh import groups
from mesher.engines.gmsh.match import match_entities, read_topology
from mesher.engines.gmsh.session import Session, import_brep
from mesher.engines.gmsh.settings import PP
from mesher.plan import make_plan
from mesher.run import mesh_folder


@pytest.fixture(scope="module")
def double_bottom(repaired):
    return repaired("double_bottom")


def _plan(folder: Path):
    manifest = manifest_mod.read(folder / "manifest.json")
    with Session():
        import_brep(folder / "geometry.brep")
        ents = match_entities(manifest)
        plan = make_plan(manifest, read_topology(ents), PP.plan, None)
    return manifest, plan


def test_structured_faces_are_grouped_apart_after_the_others(double_bottom):
    manifest, plan = _plan(double_bottom)
    structured = {f for f, kind in plan.algorithm.items() if kind == "structured"}
    assert 0 < len(structured) < len(manifest.faces)
    cut = groups.face_groups(manifest, structured=structured)
    assert sorted(f for g in cut for f in g) == sorted(f.index for f in manifest.faces)
    kinds = [{f in structured for f in g} for g in cut]
    assert all(len(k) == 1 for k in kinds)  # no group mixes the two
    first_structured = next(i for i, k in enumerate(kinds) if k == {True})
    assert all(k == {True} for k in kinds[first_structured:])
    largest = max(len(g) for g in cut if g[0] in structured)
    assert largest <= groups.STRUCTURED_GROUP_FACTOR * max(
        groups.MIN_FACES_PER_GROUP, -(-len(manifest.faces) // groups.MAX_GROUPS))
    assert groups.face_groups(manifest, structured=structured) == cut


def test_structured_faces_keep_their_grid_and_the_quality_it_gives(double_bottom):
    result = mesh_folder(double_bottom, isolated=False, jobs=2)
    mesh = result.mesh
    _, plan = _plan(double_bottom)
    structured = [f for f, kind in plan.algorithm.items() if kind == "structured"]
    for face in structured:  # a transfinite grid: all quads, every inside node in four of them
        quads = mesh.quads[mesh.quad_face == face]
        assert not np.any(mesh.tria_face == face)
        sides = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
        edges, times = np.unique(sides, axis=0, return_counts=True)
        inside = np.setdiff1d(np.unique(quads), edges[times == 1].ravel())  # not on the face's outline
        counts = np.bincount(quads.ravel(), minlength=len(mesh.nodes))[inside]
        assert np.all(counts == 4), face
    q = metrics.quality_summary(mesh.nodes, mesh.quads, mesh.trias)
    # before the structured faces were grouped apart: 94.20 / 83.61 / 97.71
    assert q["eta_bar"] >= 95.0 and q["xi"] >= 88.0 and q["tau"] >= 97.7, q


def test_structured_faces_mesh_the_same_whatever_their_groups(double_bottom, monkeypatch):
    """A transfinite face's grid follows from its curves' nodes alone, so the size of the
    structured faces' groups (`STRUCTURED_GROUP_FACTOR`, chosen for the forks it costs)
    changes no node and no element. (The structured faces on planes are meshed in the
    meshing process unless `transfinite_here` is 0: gmsh meshes them in groups here.)"""
    def meshed(factor):
        monkeypatch.setattr(groups, "STRUCTURED_GROUP_FACTOR", factor)
        result = mesh_folder(double_bottom, isolated=False, jobs=2, extra={"transfinite_here": 0})
        return result.mesh, result.stats["face_groups"]

    default, default_groups = meshed(groups.STRUCTURED_GROUP_FACTOR)
    small, small_groups = meshed(1)
    assert small_groups > default_groups
    assert np.array_equal(small.nodes, default.nodes)
    assert np.array_equal(small.quads, default.quads) and np.array_equal(small.trias, default.trias)
    assert np.array_equal(small.quad_face, default.quad_face)


def _same_mesh_up_to_numbering(one, other, tolerance):
    """Two meshes with the same nodes (to `tolerance` mm) and the same elements on the
    same faces, whatever their nodes' numbers."""
    from scipy.spatial import cKDTree

    assert one.nodes.shape == other.nodes.shape
    distance, partner = cKDTree(other.nodes).query(one.nodes)
    assert distance.max() <= tolerance, distance.max()
    assert len(np.unique(partner)) == len(partner)  # one node for one node
    for mine, theirs, mine_face, their_face in ((one.quads, other.quads, one.quad_face, other.quad_face),
                                                (one.trias, other.trias, one.tria_face, other.tria_face)):
        assert np.array_equal(mine_face, their_face)
        assert np.array_equal(partner[mine], theirs)  # the same corners in the same order


@pytest.mark.parametrize("fixture", ["double_bottom", "deck_panel_dirty"])
def test_structured_faces_meshed_here_are_gmsh_s_grids(repaired, fixture):
    """The structured faces on planes meshed in the meshing process (`direct`) get the
    nodes and elements gmsh's transfinite mesher gives them in face groups, and the
    other faces what they got before."""
    folder = repaired(fixture)
    here = mesh_folder(folder, isolated=False, jobs=2)
    by_gmsh = mesh_folder(folder, isolated=False, jobs=2, extra={"transfinite_here": 0})
    assert here.stats["faces_transfinite_here"] > 0 and "faces_transfinite_here" not in by_gmsh.stats
    assert here.stats["face_groups"] <= by_gmsh.stats["face_groups"]
    _same_mesh_up_to_numbering(here.mesh, by_gmsh.mesh, 1e-6)
    assert here.stats["sicn_min"] == pytest.approx(by_gmsh.stats["sicn_min"], abs=1e-9)
    assert here.stats["sicn_mean"] == pytest.approx(by_gmsh.stats["sicn_mean"], abs=1e-9)
    assert here.stats["sicn_below_0.3"] == by_gmsh.stats["sicn_below_0.3"]


def test_options_that_change_grids_leave_them_to_gmsh(double_bottom):
    """Smoothing above 1 smooths gmsh's transfinite grids and an optimisation pass moves
    nodes: the faces are then meshed by gmsh, in groups."""
    from mesher.engines.gmsh.direct import meshed_here_allowed

    opts, _ = PP.gmsh_options(100, in_groups=True)
    assert meshed_here_allowed(PP, opts)
    for extra in ({"Mesh.Smoothing": 5}, {"optimize": "Laplace2D"}, {"transfinite_here": 0},
                  {"Mesh.ElementOrder": 2}):
        settings = PP.with_extra(extra)
        assert not meshed_here_allowed(settings, settings.gmsh_options(100, in_groups=True)[0]), extra
    smoothed = mesh_folder(double_bottom, isolated=False, jobs=2, extra={"Mesh.Smoothing": 5})
    assert "faces_transfinite_here" not in smoothed.stats
