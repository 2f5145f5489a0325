"""Moving the inner nodes of a face towards square corners (`mesher.relocate`), and the
gmsh engine doing so on the plan's `relocated` faces after meshing them."""
from __future__ import annotations

import numpy as np
import pytest

import metrics
from mesher import checks
from mesher import manifest as manifest_mod
from mesher.engines.gmsh.match import match_entities, read_topology
from mesher.engines.gmsh.session import Session, import_brep
from mesher.engines.gmsh.settings import PP
from mesher.plan import make_plan
from mesher.engines.netgen import available as netgen_available
from mesher.relocate import face_measures, relocate_face, relocate_raw
from mesher.run import mesh_folder
from metrics.conformity import check_conformity

from conftest import reference_file


def _grid(corners: np.ndarray, n: int, m: int, lift=None):
    """A structured n x m quad grid on the bilinear patch of `corners` (4 x 2, counter-
    clockwise), as a free mesher leaves a skewed face: every quad leans. `lift(x, y)`
    gives a z for a warped face."""
    s, t = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, m + 1), indexing="ij")
    s, t = s.ravel(), t.ravel()
    a, b, c, d = corners
    xy = (np.outer((1 - s) * (1 - t), a) + np.outer(s * (1 - t), b) + np.outer(s * t, c)
          + np.outer((1 - s) * t, d))
    z = lift(xy[:, 0], xy[:, 1]) if lift else np.zeros(len(xy))
    xyz = np.column_stack([xy, z])
    at = lambda i, j: i * (m + 1) + j  # noqa: E731
    quads = np.array([[at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)] for i in range(n) for j in range(m)])
    i, j = np.divmod(np.arange(len(xyz)), m + 1)
    inner = (i > 0) & (i < n) & (j > 0) & (j < m)
    return xyz, quads, inner


TRAPEZOID = np.array([[0.0, 0.0], [1000.0, 0.0], [800.0, 500.0], [-100.0, 500.0]])


def test_a_skewed_face_gets_square_corners_inside_and_keeps_its_outline():
    xyz, quads, inner = _grid(TRAPEZOID, 20, 10)
    before = face_measures(xyz, quads, np.zeros((0, 3), dtype=np.int64))
    moved = relocate_face(xyz, quads, np.zeros((0, 3)), inner)
    assert moved is not None and moved.shape == (inner.sum(), 3)
    after_xyz = xyz.copy()
    after_xyz[inner] = moved
    after = face_measures(after_xyz, quads, np.zeros((0, 3), dtype=np.int64))
    # the skewed grid: no quad within 80-100 degrees; moved: most of them (133 of 200)
    assert before["xi"] == 0
    assert after["xi"] >= 0.6 * len(quads)
    assert after["eta"] > before["eta"]
    assert after["broken"] == 0
    assert np.allclose(moved[:, 2], 0.0)  # stays in the face's plane
    summary = metrics.quality_summary(after_xyz, quads, np.zeros((0, 3), dtype=np.int64))
    assert summary["n_folded"] == 0 and summary["min_quad_angle_deg"] > 45
    # the same input gives the same positions, bit for bit
    again = relocate_face(xyz, quads, np.zeros((0, 3)), inner)
    assert again.tobytes() == moved.tobytes()


def test_a_square_grid_is_left_alone():
    square = np.array([[0.0, 0.0], [600.0, 0.0], [600.0, 400.0], [0.0, 400.0]])
    xyz, quads, inner = _grid(square, 6, 4)
    assert relocate_face(xyz, quads, np.zeros((0, 3)), inner) is None


def test_a_warped_face_is_moved_only_with_its_surface():
    def lift(x, y):
        return 2e-4 * x * y  # a hyperbolic paraboloid, about 100 mm of warp

    xyz, quads, inner = _grid(TRAPEZOID, 20, 10, lift)
    assert relocate_face(xyz, quads, np.zeros((0, 3)), inner) is None  # nowhere to put the nodes

    calls = []

    def on_surface(points):
        calls.append(len(points))
        out = points.copy()
        for _ in range(20):  # the nearest point of z = k x y, by Newton steps on (x, y)
            x, y = out[:, 0], out[:, 1]
            r = np.column_stack([x - points[:, 0], y - points[:, 1], lift(x, y) - points[:, 2]])
            gx, gy = 2e-4 * y, 2e-4 * x
            step_x = r[:, 0] + r[:, 2] * gx
            step_y = r[:, 1] + r[:, 2] * gy
            out[:, 0] -= step_x / (1 + gx * gx)
            out[:, 1] -= step_y / (1 + gy * gy)
            out[:, 2] = lift(out[:, 0], out[:, 1])
        return out

    moved = relocate_face(xyz, quads, np.zeros((0, 3)), inner, on_surface)
    assert moved is not None and calls == [inner.sum()]
    assert np.allclose(moved[:, 2], lift(moved[:, 0], moved[:, 1]), atol=1e-6)
    after_xyz = xyz.copy()
    after_xyz[inner] = moved
    no_trias = np.zeros((0, 3), dtype=np.int64)
    assert face_measures(after_xyz, quads, no_trias)["xi"] > 2 * face_measures(xyz, quads, no_trias)["xi"]


def _plan(folder, **settings):
    manifest = manifest_mod.read(folder / "manifest.json")
    with Session():
        import_brep(folder / "geometry.brep")
        ents = match_entities(manifest)
        plan = make_plan(manifest, read_topology(ents), PP.plan.replace_from(settings), None)
    return manifest, plan


def test_the_plan_relocates_no_web_strip_and_no_plain_rectangle(repaired):
    folder = repaired("deck_panel")
    manifest, plan = _plan(folder)
    relocated = set(plan.relocated)
    assert relocated and plan.relocated == sorted(relocated)
    patches = {p.face: p for p in plan.structured}
    for face in manifest.faces:
        kind = plan.algorithm[face.index]
        if face.role == "web_strip":
            assert face.index not in relocated
        elif kind in ("free", "skewed"):
            assert face.index in relocated
        elif face.eta is not None and face.eta >= 0.98 and all(len(s) == 1 for s in patches[face.index].sides):
            assert face.index not in relocated  # a rectangle's even grid is square
        if face.index in patches and any(sum(plan.divisions[e] for e in side) == 1
                                         for side in patches[face.index].sides):
            assert face.index not in relocated  # one element across: no node inside
    assert _plan(folder, relocate="none")[1].relocated == []
    free_only = set(_plan(folder, relocate="free")[1].relocated)
    assert free_only == {f for f in relocated if plan.algorithm[f] != "structured"}


def test_deck_panel_gains_and_stays_conforming_and_deterministic(repaired):
    folder = repaired("deck_panel")
    kept = mesh_folder(folder, isolated=False, jobs=1, extra={"relocate": "none"}).mesh
    one = mesh_folder(folder, isolated=False, jobs=1)
    two = mesh_folder(folder, isolated=False, jobs=2)
    moved = one.mesh
    assert one.stats["faces_relocated"] > 0
    # the same elements, the boundary nodes where they were
    assert np.array_equal(kept.quads, moved.quads) and np.array_equal(kept.trias, moved.trias)
    assert moved.nodes.tobytes() == two.mesh.nodes.tobytes()
    shifted = np.linalg.norm(moved.nodes - kept.nodes, axis=1) > 1e-9
    assert shifted.any()
    assert not np.any(shifted[np.unique(moved.beams)])  # the stiffeners' nodes stay
    assert not np.any(shifted[list(moved.point_nodes.values())])  # and the load points'
    q0 = metrics.quality_summary(kept.nodes, kept.quads, kept.trias)
    q1 = metrics.quality_summary(moved.nodes, moved.quads, moved.trias)
    assert q1["xi"] >= q0["xi"] + 2.0 and q1["eta_bar"] > q0["eta_bar"]
    assert q1["delta"] <= q0["delta"] and q1["n_folded"] == 0
    conformity = check_conformity(moved.nodes, moved.quads, moved.trias, moved.beams)
    assert conformity["hanging_nodes"] == 0 and conformity["beams_off_shell_nodes"] in (0, None)
    assert checks.web_cross_sections(moved, manifest_mod.read(folder / "manifest.json"))["exact"] == \
        checks.web_cross_sections(kept, manifest_mod.read(folder / "manifest.json"))["exact"]


def test_w1_meets_the_project_targets(tmp_path):
    from shipcad.api import repair_file

    repair_file(reference_file("W1"), tmp_path / "W1", force=True)
    result = mesh_folder(tmp_path / "W1", isolated=False)
    mesh = result.mesh
    q = metrics.quality_summary(mesh.nodes, mesh.quads, mesh.trias)
    # without the relocation: 92.7 / 74.1 / 97.2 / 0.36
    assert q["eta_bar"] >= 94.0 and q["xi"] >= 80.0 and q["tau"] >= 97.0 and q["delta"] <= 1.0
    sections = checks.web_cross_sections(mesh, manifest_mod.read(tmp_path / "W1" / "manifest.json"))
    assert sections["exact"] == sections["cross_sections"]
    assert check_conformity(mesh.nodes, mesh.quads, mesh.trias, mesh.beams)["hanging_nodes"] == 0


def test_a_raw_mesh_moves_only_its_faces_inner_nodes():
    """`relocate_raw` (netgen's meshes): two skewed faces side by side, one beam along
    their shared edge's neighbour row: the shared edge, the outline and the beam's nodes
    stay; the rest of each face moves and gains."""
    from mesher.build import RawMesh

    left, quads, inner = _grid(TRAPEZOID, 20, 10)
    right = left.copy()
    right[:, 1] = 1000.0 - right[:, 1]  # the mirror image across y = 500: shares the edge y = 500
    shared_edge = np.flatnonzero(np.isclose(left[:, 1], 500.0))
    ids_left = np.arange(len(left))
    ids_right = np.arange(len(left), 2 * len(left))
    ids_right[np.isin(np.arange(len(right)), shared_edge)] = shared_edge  # one node where they meet
    coords = np.concatenate([left, right])
    beam_row = np.flatnonzero(np.isclose(left[:, 1], 250.0) & inner)  # a stiffener inside the left face
    raw = RawMesh(node_ids=np.arange(2 * len(left)), coords=coords.copy(),
                  quads=[(0, ids_left[quads]), (1, ids_right[quads][:, ::-1])],
                  beams=[(7, np.column_stack([beam_row[:-1], beam_row[1:]]))])
    assert relocate_raw(raw, [0, 1]) == 2
    moved = np.linalg.norm(raw.coords - coords, axis=1) > 1e-9
    assert not moved[shared_edge].any() and not moved[beam_row].any()
    assert not moved[~np.concatenate([inner, inner])].any()  # outlines stay
    assert moved[np.flatnonzero(inner & ~np.isin(np.arange(len(left)), beam_row))].any()
    assert moved[len(left) + np.flatnonzero(inner)].any()
    no_trias = np.zeros((0, 3), dtype=np.int64)
    assert face_measures(raw.coords, ids_left[quads], no_trias)["xi"] > face_measures(coords, ids_left[quads],
                                                                                     no_trias)["xi"]
    assert relocate_raw(raw, []) == 0


@pytest.mark.skipif(not netgen_available(), reason="netgen-mesher is not installed")
def test_netgen_meshes_gain_too(repaired):
    folder = repaired("deck_panel")
    kept = mesh_folder(folder, isolated=False, backend="netgen", extra={"relocate": "none"})
    moved = mesh_folder(folder, isolated=False, backend="netgen")
    assert moved.stats["faces_relocated"] > 0 and kept.stats["faces_relocated"] == 0
    q0 = metrics.quality_summary(kept.mesh.nodes, kept.mesh.quads, kept.mesh.trias)
    q1 = metrics.quality_summary(moved.mesh.nodes, moved.mesh.quads, moved.mesh.trias)
    assert q1["xi"] >= q0["xi"] + 3.0 and q1["delta"] <= q0["delta"]  # measured 83.4 -> 90.2
    assert check_conformity(moved.mesh.nodes, moved.mesh.quads, moved.mesh.trias)["hanging_nodes"] == 0


def test_a_face_gmsh_cannot_answer_for_keeps_its_mesh(repaired, monkeypatch):
    """A gmsh error while relocating a face leaves that face as meshed, and the meshing
    goes on (here every face fails, in the groups' children, which fork with the patch)."""
    import mesher.engines.gmsh.relocate as gmsh_relocate

    folder = repaired("deck_panel")
    # every structured face meshed by gmsh: with relocate none those it would move are
    # meshed in this process (`direct`), with nodes the same but for the last bits
    by_gmsh = {"transfinite_here": 0}
    kept = mesh_folder(folder, isolated=False, jobs=1, extra={"relocate": "none", **by_gmsh}).mesh

    def face_mesh(tag):
        raise Exception("gmsh: unknown model entity")  # as gmsh raises

    monkeypatch.setattr(gmsh_relocate, "_face_mesh", face_mesh)
    result = mesh_folder(folder, isolated=False, jobs=1, extra=by_gmsh)
    assert result.stats["faces_relocated"] == 0
    assert result.mesh.nodes.tobytes() == kept.nodes.tobytes()
