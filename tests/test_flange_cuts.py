"""Half-flanges cut where the web below them is cut, and a STEP every reader takes with the cuts.

deck_panel's webs 4 and 7 carry a half-flange either side of their foot (plates 5, 6 and
8, 9, 75 mm wide). The virtual stiffeners beside the webs' openings are carried across
them, so each flange piece is four-sided with one edge on the web side and is meshed
structured: no triangles on the half-flanges, tau above 97.

The STEP then has web 7's half-flange pieces as a manifold patch of their own, which
OCCT 7.6's reader (FreeCAD 0.20) glued into the deck's shell though they do not touch it
("Not connected"); the file's shells are the manifold patches themselves now."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import FIXTURES
from mesher import manifest as manifest_io
from shipcad import reread as rr
from shipcad.api import repair_file
from shipcad.cad_export import manifold_patches

HALF_FLANGES = {4: (5, 6), 7: (8, 9)}
"""deck_panel: web -> the half-flanges on its foot."""
FOOT_Z = -400.0


@pytest.fixture(scope="module")
def deck(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("deck") / "out"
    repair_file(FIXTURES / "deck_panel.json", out)
    return out


def _faces_of(manifest, plate: int):
    return [f for f in manifest.faces if any(s.kind == "plate" and s.id == plate for s in f.sources)]


def _web_cross_positions(manifest, web: int) -> list[float]:
    """x of the web's edges across its height (virtual stiffeners and cuts), from the manifest."""
    out = []
    for e in manifest.edges:
        if "virtual_stiffener" in e.roles and "web_height" in e.roles and any(s.id == web for s in e.sources):
            out.append(round(e.midpoint[0], 3))
    return sorted(set(out))


def test_every_web_cut_and_stiffener_runs_across_the_half_flanges(deck):
    manifest = manifest_io.read(deck / "manifest.json")
    for web, flanges in HALF_FLANGES.items():
        across = _web_cross_positions(manifest, web)
        assert len(across) >= 4, across  # two stiffeners beside each opening at least
        for flange in flanges:
            cuts = sorted(round(e.midpoint[0], 3) for e in manifest.edges
                          if "virtual_stiffener" in e.roles and any(s.id == web for s in e.sources)
                          and abs(e.midpoint[2] - FOOT_Z) < 1e-6 and abs(e.length - 75.0) < 1e-6
                          and _on_flange(manifest, flange, e))
            assert cuts == across, (web, flange, cuts, across)


def _on_flange(manifest, flange: int, edge) -> bool:
    corners = np.array(next(p.corners for p in manifest.plates if p.id == flange), dtype=float)
    lo, hi = corners.min(axis=0) - 1e-6, corners.max(axis=0) + 1e-6
    return bool(np.all(lo <= edge.midpoint) and np.all(np.asarray(edge.midpoint) <= hi))


def test_each_half_flange_piece_is_four_sided_with_one_edge_on_the_web(deck):
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE

    from shipcad.cad_export import read_cad_file
    from shipcad.repair.fuse import shape_map, sub_shapes

    manifest = manifest_io.read(deck / "manifest.json")
    shape, _ = read_cad_file(deck / "geometry.brep")
    faces, edges = shape_map(shape, TopAbs_FACE), shape_map(shape, TopAbs_EDGE)
    for web, flanges in HALF_FLANGES.items():
        for flange in flanges:
            pieces = _faces_of(manifest, flange)
            assert len(pieces) == len(_web_cross_positions(manifest, web)) + 1
            for piece in pieces:
                assert piece.role == "flange"
                own = {edges.FindIndex(e) for e in sub_shapes(faces.FindKey(piece.index), TopAbs_EDGE)}
                on_web = [k for k in own if any(s.id == web for s in manifest.edge(k).sources)
                          and "plate_boundary" in manifest.edge(k).roles]
                assert len(own) == 4, (flange, piece.index, sorted(own))
                assert len(on_web) == 1, (flange, piece.index, on_web)


def test_the_half_flanges_mesh_without_triangles_and_the_deck_gains(deck):
    import metrics
    from mesher.run import mesh_folder

    manifest = manifest_io.read(deck / "manifest.json")
    result = mesh_folder(deck)
    mesh = result.mesh
    flange_faces = {f.index for w in HALF_FLANGES.values() for p in w for f in _faces_of(manifest, p)}
    quad_faces, tria_faces = set(mesh.quad_face.tolist()), set(mesh.tria_face.tolist())
    assert flange_faces <= quad_faces
    assert not tria_faces & flange_faces, sorted(tria_faces & flange_faces)
    q = metrics.quality_summary(mesh.nodes, mesh.quads, mesh.trias)
    c = metrics.check_conformity(mesh.nodes, mesh.quads, mesh.trias)
    assert c["hanging_nodes"] == 0
    assert q["tau"] >= 97.0 and q["eta_bar"] >= 95.0 and q["xi"] >= 85.0, q  # main: 96.83, 94.15, 80.17


def test_manifold_patches_stop_at_junctions_and_never_hold_three_faces_of_an_edge():
    # 0 and 1 share edge "a"; 0, 2 and 3 meet at the junction "j"; 4 continues 2 across "c"
    faces = [["a", "j", "x"], ["a", "y"], ["j", "c"], ["j", "z"], ["c", "w"]]
    assert manifold_patches(faces) == [[0, 1], [2, 4], [3]]
    # a ring of four faces whose last join would give edge "e" a third face in one patch
    ring = [["p", "e"], ["p", "q", "e"], ["q", "r"], ["r", "e"]]
    patches = manifold_patches(ring)
    for patch in patches:
        counts = {}
        for f in patch:
            for e in set(ring[f]):
                counts[e] = counts.get(e, 0) + 1
        assert max(counts.values()) <= 2, patches
    assert sorted(f for p in patches for f in p) == [0, 1, 2, 3]


def _step_shells(path: Path) -> list[list]:
    """Each open shell of a STEP file as its faces' edge entities, read with OCCT's own
    STEP parser (no transfer, so no shape healing regroups them)."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.STEPControl import STEPControl_Reader
    from OCP.StepShape import StepShape_OpenShell

    from shipcad.cad_export import _step_face_edges

    reader = STEPControl_Reader()
    assert reader.ReadFile(str(path)) == IFSelect_ReturnStatus.IFSelect_RetDone
    model = reader.StepModel()
    shells = []
    for i in range(1, model.NbEntities() + 1):
        entity = model.Value(i)
        if isinstance(entity, StepShape_OpenShell):
            shells.append([_step_face_edges(entity.CfsFacesValue(k)) for k in range(1, entity.NbCfsFaces() + 1)])
    return shells


@pytest.mark.parametrize("name", ("deck_panel", "double_bottom", "grid_4x4"))
def test_every_step_shell_is_one_manifold_patch_and_readers_share_its_edges(name, deck, tmp_path):
    out = deck if name == "deck_panel" else tmp_path / "out"
    if name != "deck_panel":
        repair_file(FIXTURES / f"{name}.json", out)
    shells = _step_shells(out / "geometry.step")
    assert shells
    for faces in shells:
        assert len(manifold_patches(faces)) == 1
        counts = {}
        for edges in faces:
            for e in set(edges):
                counts[e] = counts.get(e, 0) + 1
        assert max(counts.values()) <= 2
    # one surface model per connected set: the shells share their edges in what OCP reads
    step = rr.ocp_seen(out / "geometry.step")
    assert step["valid"] and step["shells"] == len(shells)
    assert step["faces"] == len(manifest_io.read(out / "manifest.json").step.faces)


@pytest.mark.skipif(shutil.which("freecadcmd") is None, reason="freecadcmd is not installed")
@pytest.mark.parametrize("name", ("double_bottom", "grid_4x4"))
def test_freecad_reads_the_other_fixtures_steps_valid(name, tmp_path):
    out = tmp_path / "out"
    repair_file(FIXTURES / f"{name}.json", out)
    seen = rr.reread("freecad", out / "geometry.step", 0)
    ocp = rr.ocp_seen(out / "geometry.step")
    assert seen.get("valid") is True and seen.get("check_errors") == 0, seen
    assert (seen["faces"], seen["edges"], seen["vertices"]) == (ocp["faces"], ocp["edges"], ocp["vertices"])
