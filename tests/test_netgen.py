"""The netgen backend: `shipcad mesh DIR --backend netgen` on repaired fixtures gives a
conforming mesh with every response point a node and beams on shell nodes, in every
export format; the plan it applies is the one gmsh applies; its errors are one line.

netgen-mesher must not be imported here (its OpenCASCADE would meet OCP's), so whether
it is installed is asked of a child process, and the tests skip when it is not."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import metrics  # noqa: E402
from mesher import checks, stage  # noqa: E402
from mesher import manifest as manifest_mod  # noqa: E402
from mesher.backends import BACKENDS, EntityMatchError, MeshingError, MeshOptions, SettingsError  # noqa: E402
from mesher.engines.netgen import NetgenSettings, available  # noqa: E402
from mesher.engines.netgen.match import match_kind  # noqa: E402
from mesher.engines.netgen.structured import FaceSurface, structure_faces  # noqa: E402
from mesher.plan import MeshPlan, Patch  # noqa: E402
from mesher.run import mesh_folder  # noqa: E402

NAMES = ("deck_panel", "warped_patch")
PLAN_KEYS = ("size", "size_source", "embedded_edges", "embedded_vertices", "structured_dropped",
             "narrow_unstructured", "web_strips", "web_strips_structured")

needs_netgen = pytest.mark.skipif(not available(), reason="netgen-mesher is not installed (pip install '.[netgen]')")


@pytest.fixture(scope="module")
def meshed(repaired, tmp_path_factory):
    """name -> (repaired folder, CLI output folder, exit code, netgen MeshResult, gmsh MeshResult)."""
    cache = {}

    def get(name: str):
        if name not in cache:
            folder = repaired(name)
            out = tmp_path_factory.mktemp(f"{name}-netgen")
            proc = subprocess.run([sys.executable, "-m", "shipcad", "mesh", str(folder), "-o", str(out),
                                   "--backend", "netgen", "--force"], capture_output=True, text=True, cwd=ROOT)
            cache[name] = (folder, out, proc, mesh_folder(folder, backend="netgen"), mesh_folder(folder))
        return cache[name]

    return get


def free_edges(mesh) -> tuple[float, int]:
    """Total length of the mesh's free edges and the number of loops they form."""
    pairs = metrics.check_conformity(mesh.nodes, mesh.quads, mesh.trias)["free_edge_array"]
    length = float(np.linalg.norm(mesh.nodes[pairs[:, 0]] - mesh.nodes[pairs[:, 1]], axis=1).sum())
    parent = {int(n): int(n) for n in pairs.ravel()}

    def find(n):
        while parent[n] != n:
            parent[n] = parent[parent[n]]
            n = parent[n]
        return n

    for a, b in pairs.tolist():
        parent[find(a)] = find(b)
    return length, len({find(n) for n in parent})


@needs_netgen
@pytest.mark.parametrize("name", NAMES)
def test_cli_writes_every_format_readable_by_meshio(meshed, name):
    _, out, proc, _, _ = meshed(name)
    assert proc.returncode in (0, 3), proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["backend"] == "netgen"
    assert report["scores"]["conformity"]["hanging_nodes"] == 0
    assert report["scores"]["response_points"]["not_nodes"] == []
    shells = report["counts"]["quads"] + report["counts"]["trias"]
    for ext in stage.MESH_FORMATS:
        m = meshio.read(out / f"mesh.{ext}")
        n = sum(len(b.data) for b in m.cells if b.type.startswith(("quad", "triangle")))
        assert n == shells, ext
        assert len(m.points) >= report["counts"]["nodes"]


@needs_netgen
@pytest.mark.parametrize("name", NAMES)
def test_mesh_is_conforming_with_points_and_beams_on_nodes(meshed, name):
    folder, _, _, result, gmsh = meshed(name)
    man = manifest_mod.read(folder / "manifest.json")
    m = result.mesh
    assert result.backend == "netgen" and len(m.quads) > 0.8 * m.n_shells
    c = metrics.check_conformity(m.nodes, m.quads, m.trias, m.beams)
    assert c["hanging_nodes"] == 0 and c["duplicate_nodes"] == 0 and c["duplicate_elements"] == 0
    # the free edges run along the BREP's own boundary, as gmsh's do: the same loops, as
    # long but for the chords along the openings' arcs (netgen divides those itself)
    length, loops = free_edges(m)
    gmsh_length, gmsh_loops = free_edges(gmsh.mesh)
    assert loops == gmsh_loops and length == pytest.approx(gmsh_length, rel=1e-2)
    points = checks.response_points(m, man)
    assert points["total"] > 0 and points["not_nodes"] == []
    shell_nodes = np.union1d(m.quads.ravel(), m.trias.ravel())
    assert len(m.beams) > 0 and np.all(np.isin(m.beams, shell_nodes))
    assert sorted(set(m.beam_edge.tolist())) == sorted(e.index for e in man.edges if e.rod is not None)
    assert checks.divisions(m, man)["violations"] == 0 == result.stats["web_rule_violations"]


@needs_netgen
@pytest.mark.parametrize("name", NAMES)
def test_netgen_applies_the_plan_gmsh_applies(meshed, name):
    _, _, _, result, gmsh = meshed(name)
    assert {k: result.stats[k] for k in PLAN_KEYS} == {k: gmsh.stats[k] for k in PLAN_KEYS}
    assert result.stats["structured_planned"] == gmsh.stats["faces_structured"] > 0
    # the adapter meshes the plan's structured faces as grids where netgen's side nodes
    # allow it; strips then have no node inside, as gmsh's transfinite strips have none
    assert 0.8 * gmsh.stats["faces_structured"] <= result.stats["faces_structured"] <= gmsh.stats["faces_structured"]
    left = result.stats["structured_planned"] - result.stats["faces_structured"]
    assert (left > 0) == any("meshed free by netgen" in msg for msg in result.messages)
    assert result.stats["web_strips_one_across"] >= gmsh.stats["web_strips_structured"]


@needs_netgen
@pytest.mark.parametrize("name", NAMES)
def test_shells_turn_about_each_face_as_gmsh_turns_them(meshed, name):
    """The builder orients by the worker's face normals: every face's shells turn the
    way gmsh's do (both follow the BREP face's orientation)."""
    _, _, _, result, gmsh = meshed(name)

    def face_normals(mesh) -> dict[int, np.ndarray]:
        p = mesh.nodes[mesh.quads]
        n = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
        n /= np.linalg.norm(n, axis=1)[:, None]
        return {int(f): n[mesh.quad_face == f] for f in np.unique(mesh.quad_face)}

    ours, theirs = face_normals(result.mesh), face_normals(gmsh.mesh)
    assert set(ours) == set(theirs)
    for face, normals in ours.items():
        assert np.all(normals @ theirs[face].mean(axis=0) > 0), face


@needs_netgen
def test_netgen_is_deterministic(meshed):
    folder, _, _, first, _ = meshed("deck_panel")
    again = mesh_folder(folder, backend="netgen").mesh
    for name in ("nodes", "quads", "trias", "beams", "quad_face", "tria_face", "beam_edge"):
        assert np.array_equal(getattr(first.mesh, name), getattr(again, name)), name
    assert first.mesh.point_nodes == again.point_nodes


@needs_netgen
def test_errors_are_one_line(repaired):
    deck = repaired("deck_panel")
    other = manifest_mod.read(repaired("warped_patch") / "manifest.json")
    with pytest.raises(EntityMatchError) as exc:
        BACKENDS["netgen"](deck / "geometry.brep", other, MeshOptions())
    assert "\n" not in str(exc.value) and "netgen" in str(exc.value)
    with pytest.raises(MeshingError, match="within 0.01 s"):
        mesh_folder(deck, backend="netgen", extra={"timeout": 0.01})


def test_settings_are_typed_and_unknown_names_refused():
    s = NetgenSettings().with_extra({"grading": 0.5, "transfinite": "strips"})
    assert s.grading == 0.5 and s.plan.transfinite == "strips"
    assert NetgenSettings.from_json(json.loads(json.dumps(s.to_json()))) == s
    with pytest.raises(SettingsError, match="unknown netgen setting 'Mesh.Algorithm'"):
        NetgenSettings().with_extra({"Mesh.Algorithm": 8})
    with pytest.raises(SettingsError, match="grading"):
        NetgenSettings().with_extra({"grading": 2})


def test_entities_matched_by_position_when_out_of_order():
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    assert match_kind("vertex", pts, pts, 1e-6) == ([1, 2, 3], 0)
    assert match_kind("vertex", pts[[2, 0, 1]], pts, 1e-6) == ([3, 1, 2], 3)
    with pytest.raises(EntityMatchError, match="netgen vertex 1 .* matches no manifest vertex"):
        match_kind("vertex", pts + 5.0, pts, 1e-6)
    with pytest.raises(EntityMatchError, match="netgen reads 2 vertices in the BREP, the manifest lists 3"):
        match_kind("vertex", pts[:2], pts, 1e-6)


def test_stage_raises_the_flag_when_the_web_rule_is_broken(repaired, monkeypatch):
    """Whichever engine meshed: an edge the web rule fixes off its count raises the flag."""
    folder = repaired("deck_panel")
    ok = stage.run_stage(folder, stage.MeshSettings(tau_min=0))
    assert not ok.flagged and "web_rule_violations" not in ok.report["quality_flag"]
    real = checks.divisions
    monkeypatch.setattr(checks, "divisions", lambda mesh, man: {**real(mesh, man), "violations": 2})
    broken = stage.run_stage(folder, stage.MeshSettings(tau_min=0))
    assert broken.flagged and broken.fullquad is not None
    assert broken.report["quality_flag"]["web_rule_violations"] == 2
    assert any("2 web edges off the 1-element rule" in line for line in stage.summary_lines(broken.report))


def bent(x, y):
    return 0.1 * x * x


def square_face(height=lambda x, y: 0.0) -> tuple[MeshPlan, dict]:
    """A 3 x 2 face (face 1) at z = height(x, y) whose sides netgen divided 3, 2, 3, 2,
    meshed by "netgen" as two triangles; the plan structures it."""
    xy = [(0, 0), (3, 0), (3, 2), (0, 2), (1, 0), (2, 0), (3, 1), (2, 2), (1, 2), (0, 1)]
    coords = [(x, y, height(x, y)) for x, y in xy]
    sides = {1: [1, 5, 6, 2], 2: [2, 7, 3], 3: [3, 8, 9, 4], 4: [4, 10, 1]}
    seg_nodes = [(a, b) for edge in sides.values() for a, b in zip(edge[:-1], edge[1:])]
    seg_edge = [e for e, edge in sides.items() for _ in edge[1:]]
    patch = Patch(face=1, corners=(1, 2, 3, 4), long_sides=((1,), (3,)), height_sides=((2,), (4,)))
    plan = MeshPlan(size=1.0, size_source="test", face_sizes={1: 1.0}, vertex_sizes={}, embedded_edges={},
                    embedded_vertices={}, divisions={1: 3, 2: 2, 3: 3, 4: 2}, structured=[patch],
                    algorithm={1: "structured"}, order=[1])
    arrays = {"coords": np.array(coords, dtype=float), "seg_nodes": np.array(seg_nodes), "seg_edge": np.array(seg_edge),
              "quads": np.zeros((0, 4), dtype=np.int64), "quad_face": np.zeros(0, dtype=np.int64),
              "quad_normal": np.zeros((0, 3)), "trias": np.array([[1, 2, 3], [1, 3, 4]]),
              "tria_face": np.array([1, 1]), "tria_normal": np.array([[0, 0, 1.0], [0, 0, 1.0]])}
    return plan, arrays


def test_a_structured_face_becomes_the_grid_on_its_side_nodes():
    plan, arrays = square_face()
    st = structure_faces(plan, None, arrays)
    assert st.faces == [1] and not st.skipped
    assert len(st.trias) == 0 and len(st.quads) == 6 and np.all(st.quad_face == 1)
    assert st.coords[10:].tolist() == [[1.0, 1.0, 0.0], [2.0, 1.0, 0.0]]  # the two inner nodes
    m = metrics.check_conformity(st.coords, st.quads - 1, np.zeros((0, 3), dtype=np.int64))
    assert m["hanging_nodes"] == 0 and m["free_edges"] == 10  # the 3 + 2 + 3 + 2 side segments
    q = metrics.quality_summary(st.coords, st.quads - 1, np.zeros((0, 3), dtype=np.int64))
    assert q["xi"] == 100.0


class Bent(FaceSurface):
    """z = bent(u, v): the (u, v) of a node are its x and y."""

    def uv(self, face, nodes):
        return self.xy[np.asarray(nodes) - 1]

    def points(self, face, uv):
        return np.array([(u, v, bent(u, v)) for u, v in uv])


def test_a_curved_face_gets_its_inner_nodes_on_the_surface():
    plan, arrays = square_face(bent)
    st = structure_faces(plan, None, arrays)
    assert st.faces == [] and st.skipped == {1: "curved, with nodes inside"}  # no surface: left to netgen
    assert len(st.trias) == 2 and len(st.coords) == 10
    surface = Bent()
    surface.xy = arrays["coords"][:, :2]
    st = structure_faces(plan, None, arrays, surface=surface)
    assert st.faces == [1] and len(st.quads) == 6
    assert np.allclose(st.coords[10:], [[1.0, 1.0, 0.1], [2.0, 1.0, 0.4]])
    surface.xy = arrays["coords"][:, :2] + 0.5  # (u, v) that do not give the nodes back
    st = structure_faces(plan, None, arrays, surface=surface)
    assert st.faces == [] and "do not give its side nodes back" in st.skipped[1]


def test_worker_without_netgen_says_how_to_install_it(repaired, tmp_path):
    """The worker's errors come back as one line in error.json, even an absent netgen."""
    from mesher.engines.netgen.settings import NetgenSettings as Settings

    folder = repaired("deck_panel")
    request = tmp_path / "request.json"
    request.write_text(json.dumps({"brep": str(folder / "geometry.brep"), "manifest": str(folder / "manifest.json"),
                                   "settings": Settings().to_json(), "size": None}))
    code = ("import sys; sys.modules['netgen'] = None; sys.modules['netgen.occ'] = None\n"
            "from mesher.engines.netgen.worker import main\n"
            f"sys.exit(main([{str(request)!r}, {str(tmp_path)!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 1, proc.stderr
    error = json.loads((tmp_path / "error.json").read_text())
    assert error["kind"] == "MeshingError" and "pip install 'shipcad[netgen]'" in error["message"]
    assert "\n" not in error["message"] and not (tmp_path / "mesh.npz").exists()
