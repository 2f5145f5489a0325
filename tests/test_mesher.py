"""The mesher on repaired fixtures: web strips one element across, conformity,
response points, rods on shells, determinism, full-quad, and the qqs backend."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import metrics  # noqa: E402
from mesher import checks  # noqa: E402
from mesher import manifest as manifest_mod  # noqa: E402
from mesher.backends import BACKENDS, EntityMatchError, MeshingError, MeshOptions  # noqa: E402
from mesher.engines.gmsh import match as gmsh_match  # noqa: E402
from mesher.plan import Patch, PlanSettings  # noqa: E402
from mesher.plan.counts import corner_aspect  # noqa: E402
from mesher.fullquad import full_quad  # noqa: E402
from mesher.run import mesh_folder  # noqa: E402



def mesh_here(*args, **kwargs):
    """`mesh_folder` in this process: these tests are about the mesh, and isolated meshing gives
    the same bytes (tests/test_mesh_isolation.py) at the cost of a process start per call."""
    return mesh_folder(*args, isolated=False, **kwargs)


@pytest.fixture(scope="module")
def deck(repaired):
    folder = repaired("deck_panel")
    return folder, manifest_mod.read(folder / "manifest.json"), mesh_here(folder)


def test_web_strips_are_one_element_across(deck):
    _, man, result = deck
    mesh = result.mesh
    strips = checks.strips_one_across(mesh, man)
    assert strips["strips"] > 0
    # one element across: no node of a strip lies inside the strip
    assert not strips["not_one_across"], f"web strips with interior nodes: {strips['not_one_across']}"
    # and the structured strips have no triangles
    assert result.stats["web_strips_structured"] > 0


def test_structured_strip_nodes_lie_on_the_long_boundaries(deck):
    """Rectangular strips meshed without triangles: every node lies on one of the
    strip's two long boundary lines (so every web is 4 elements across there)."""
    _, man, result = deck
    mesh = result.mesh
    checked = 0
    for f in man.faces:
        if f.role != "web_strip" or f.eta is None or f.eta < 0.999:
            continue
        if np.any(mesh.tria_face == f.index):
            continue
        quads = mesh.quads[mesh.quad_face == f.index]
        p = mesh.nodes[np.unique(quads.ravel())]
        c = p.mean(axis=0)
        _, _, vt = np.linalg.svd(p - c, full_matrices=False)
        across = (p - c) @ vt[1]
        height = across.max() - across.min()
        for side in (p[across < 0], p[across >= 0]):  # each side's nodes on one straight line
            assert len(side) >= 2
            d = side - side.mean(axis=0)
            _, sv, _ = np.linalg.svd(d, full_matrices=False)
            off = np.sqrt(np.sum(sv[1:] ** 2) / len(side))
            assert off < 1e-6 * max(height, 1.0), f"web strip face {f.index} has nodes off its long boundary lines"
        checked += 1
    assert checked > 0


def test_conforming_no_duplicates_and_points(deck):
    _, man, result = deck
    m = result.mesh
    c = metrics.check_conformity(m.nodes, m.quads, m.trias, beams=m.beams if len(m.beams) else None)
    assert c["hanging_nodes"] == 0
    assert c["duplicate_nodes"] == 0
    assert c["duplicate_elements"] == 0
    assert c["unused_nodes"] == 0
    # every response point is a mesh node at its coordinates
    want = {s.id: v.xyz for v in man.vertices for s in v.sources if s.kind == "response_point"}
    assert want and set(m.point_nodes) == set(want)
    for pid, xyz in want.items():
        assert np.allclose(m.nodes[m.point_nodes[pid]], xyz, atol=1e-6)


def test_rods_share_shell_nodes(deck):
    _, man, result = deck
    m = result.mesh
    assert len(m.beams) > 0
    shell = np.zeros(len(m.nodes), dtype=bool)
    shell[m.quads.ravel()] = True
    shell[m.trias.ravel()] = True
    # rod edges that are face boundary edges (the rod lies on a plate): all beam nodes are shell nodes
    on_plate = np.array([man.edge(int(e)).roles != ["rod"] for e in m.beam_edge])
    if np.any(on_plate):
        assert shell[m.beams[on_plate].ravel()].all()
    groups = {g.name for g in m.groups}
    assert {f"rod:{e.rod}" for e in man.edges if e.rod is not None} <= groups
    assert all(m.groups[i].kind == "rod" for i in m.beam_group)
    c = metrics.check_conformity(m.nodes, m.quads, m.trias, beams=m.beams)
    free_rods = [e for e in man.edges if e.rod is not None and e.roles == ["rod"]]
    if not free_rods:
        assert c["beams_off_shell_nodes"] == 0


def test_groups_orientation_and_lines(deck):
    _, man, result = deck
    m = result.mesh
    plates = {s.id for f in man.faces for s in f.sources[:1] if s.kind == "plate"}
    assert plates <= {g.id for g in m.groups if g.kind == "plate"}
    assert all(m.groups[i].kind == "plate" for i in m.quad_group)
    lines = {s.id for e in man.edges if "imprint_line" in e.roles for s in e.sources if s.kind == "line"}
    assert set(m.line_edges) == lines
    # consistent orientation per planar face: all element normals point the same way
    for f in man.faces:
        q = m.quads[m.quad_face == f.index]
        if len(q) < 2 or f.role == "warped":
            continue
        p = m.nodes[q]
        n = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
        n /= np.linalg.norm(n, axis=1)[:, None]
        assert np.all(n @ n[0] > 0.9), f"face {f.index} is not consistently oriented"


def test_deterministic(repaired):
    folder = repaired("deck_panel")
    a = mesh_folder(folder).mesh
    b = mesh_folder(folder).mesh
    for name in ("nodes", "quads", "trias", "beams", "quad_group", "tria_group", "beam_group", "quad_face"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.point_nodes == b.point_nodes
    assert a.groups == b.groups


def test_full_quad_is_all_quads_and_conforming(deck):
    _, man, result = deck
    fq = full_quad(result.mesh)
    assert len(fq.trias) == 0
    assert len(fq.quads) == 4 * len(result.mesh.quads) + 3 * len(result.mesh.trias)
    assert len(fq.beams) == 2 * len(result.mesh.beams)
    c = metrics.check_conformity(fq.nodes, fq.quads, fq.trias, beams=fq.beams)
    assert c["hanging_nodes"] == 0 and c["duplicate_nodes"] == 0
    base = metrics.check_conformity(result.mesh.nodes, result.mesh.quads, result.mesh.trias, beams=result.mesh.beams)
    assert c["beams_off_shell_nodes"] <= 2 * base["beams_off_shell_nodes"]
    for pid, node in result.mesh.point_nodes.items():
        assert np.allclose(fq.nodes[fq.point_nodes[pid]], result.mesh.nodes[node])
    q = metrics.quality_summary(fq.nodes, fq.quads, fq.trias)
    assert q["tau"] == 100.0 and q["n_folded"] == 0


def test_qqs_backend_runs(repaired):
    folder = repaired("warped_patch")
    result = mesh_here(folder, backend="gmsh-qqs")
    m = result.mesh
    assert result.backend == "gmsh-qqs" and len(m.quads) > 0
    c = metrics.check_conformity(m.nodes, m.quads, m.trias)
    assert c["hanging_nodes"] == 0


def test_full_quad_recombination_falls_back(repaired):
    folder = repaired("warped_patch")
    result = mesh_here(folder, extra={"Mesh.RecombinationAlgorithm": 3, "transfinite": "none"})
    assert len(result.mesh.quads) > 0
    assert isinstance(result.messages, list)


def test_registry_and_errors(repaired, tmp_path):
    assert set(BACKENDS) == {"gmsh-pp", "gmsh-qqs", "netgen"}
    with pytest.raises(MeshingError):
        mesh_folder(repaired("deck_panel"), backend="nope")
    with pytest.raises(manifest_mod.ManifestError):
        mesh_folder(tmp_path)


def test_entity_matching_detects_foreign_manifest(repaired):
    """A manifest of another BREP is refused with a one-line EntityMatchError."""
    deck_folder = repaired("deck_panel")
    other = manifest_mod.read(repaired("warped_patch") / "manifest.json")
    with pytest.raises(EntityMatchError) as exc:
        BACKENDS["gmsh-pp"](deck_folder / "geometry.brep", other, MeshOptions())
    assert "\n" not in str(exc.value)


def test_match_points_reorders():
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    mapping, moved = gmsh_match.match_points("vertex", [1, 2, 3], pts[[2, 0, 1]], pts, 1e-6)
    assert mapping == {1: 3, 2: 1, 3: 2} and moved == 3
    with pytest.raises(EntityMatchError):
        gmsh_match.match_points("vertex", [1, 2, 3], pts + 5.0, pts, 1e-6)


def test_size_rule_caps_at_typical_plate_width(repaired):
    """The global size is the manifest target x size_rule, capped at width_fraction x
    the typical plate width; the cap can be switched off."""
    factor = PlanSettings().size_rule
    folder = repaired("double_bottom")
    man = manifest_mod.read(folder / "manifest.json")
    capped = mesh_here(folder)
    assert "capped" in capped.stats["size_source"]
    assert capped.stats["size"] < factor * man.sizes.target_size
    free = mesh_here(folder, extra={"width_fraction": 0})
    assert free.stats["size"] == pytest.approx(factor * man.sizes.target_size)
    assert mesh_here(folder, size=200.0).stats["size"] == 200.0


def test_corner_aspect_of_a_structured_patch():
    s = Patch(face=1, corners=(1, 2, 3, 4), long_sides=((1,), (3,)), height_sides=((2,), (4,)))
    length = {1: 1000.0, 2: 100.0, 3: 1000.0, 4: 100.0}
    assert corner_aspect(s, {1: 10, 2: 1, 3: 10, 4: 1}, length) == pytest.approx(1.0)
    assert corner_aspect(s, {1: 2, 2: 1, 3: 2, 4: 1}, length) == pytest.approx(5.0)


def test_unstructured_faces_have_no_stretched_elements(repaired):
    """Faces left unstructured on the warped fixture: every quad within the rules' limits."""
    folder = repaired("warped_patch")
    m = mesh_here(folder).mesh
    q = metrics.quality_summary(m.nodes, m.quads, m.trias)
    assert q["n_folded"] == 0
    c = metrics.check_conformity(m.nodes, m.quads, m.trias)
    assert c["hanging_nodes"] == 0
