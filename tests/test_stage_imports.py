"""Each stage loads only what it uses (issue 10 item 3): the meshing child checks a BREP
that `shipcad repair` wrote without OCP, as strictly as OCP does; `--help` and `validate`
load no stage; the reports say what each stage cost."""
from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mesher import manifest as manifest_mod
from mesher.backends import BrepError, GeometryMismatchError, MeshingError
from mesher.brep_text import read_numbering, read_text
from mesher.geometry_check import check_brep
from mesher.run import mesh_folder

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def deck(tmp_path_factory) -> Path:
    from shipcad.api import repair_file

    folder = tmp_path_factory.mktemp("deck")
    repair_file(ROOT / "fixtures" / "deck_panel.json", folder, force=True)
    return folder


def _copy(deck: Path, tmp_path: Path, edit=None, digest: bool = True) -> Path:
    folder = tmp_path / ("with-digest" if digest else "without-digest")
    shutil.copytree(deck, folder)
    data = json.loads((folder / "manifest.json").read_text())
    if edit is not None:
        edit(data)
    if not digest:
        data["valid_brep_sha256"] = None
    (folder / "manifest.json").write_text(json.dumps(data))
    return folder


def test_the_manifest_records_the_digest_of_the_brep_the_repair_checked(deck):
    manifest = manifest_mod.read(deck / "manifest.json")
    assert manifest.valid_brep_sha256 == hashlib.sha256((deck / "geometry.brep").read_bytes()).hexdigest()
    assert check_brep(deck / "geometry.brep", manifest) == "writer"


def test_a_malformed_digest_is_refused_when_the_manifest_is_read(deck, tmp_path):
    folder = _copy(deck, tmp_path, lambda m: m.update(valid_brep_sha256="yes, valid"))
    with pytest.raises(manifest_mod.ManifestError, match="valid_brep_sha256"):
        manifest_mod.read(folder / "manifest.json")


def test_the_meshing_child_loads_occ_only_for_a_brep_its_writer_did_not_check(deck, tmp_path):
    with pytest.raises(MeshingError, match="kernels loaded: gmsh$"):
        mesh_folder(deck, backend="isolation_backends:kernels_loaded")
    changed = _copy(deck, tmp_path)
    with open(changed / "geometry.brep", "ab") as brep:
        brep.write(b"\n")  # still a complete, valid BREP, but not the bytes the repair checked
    manifest = manifest_mod.read(changed / "manifest.json")
    assert check_brep(changed / "geometry.brep", manifest) == "BRepCheck_Analyzer"
    with pytest.raises(MeshingError, match="kernels loaded: OCP, gmsh$"):
        mesh_folder(changed, backend="isolation_backends:kernels_loaded")


def _swap_vertices(m):
    a, b = m["vertices"][3], m["vertices"][40]
    a["xyz"], b["xyz"] = b["xyz"], a["xyz"]
    a["sources"], b["sources"] = b["sources"], a["sources"]


def _embed_a_foreign_edge(m):
    own = set(m["faces"][0]["embedded_edges"])
    far = next(e["index"] for e in m["edges"][::-1] if e["index"] not in own)
    m["faces"][0]["embedded_edges"] = sorted(own | {far})


def _drop_last_face(m):
    """The manifest forgets its last face (and the STEP faces that were it)."""
    gone = m["faces"].pop()["index"]
    if m.get("step"):
        m["step"]["faces"] = [f for f in m["step"]["faces"] if f["face"] != gone]


EDITS = {
    "centroid": lambda m: m["faces"][10]["centroid"].__setitem__(2, m["faces"][10]["centroid"][2] + 50.0),
    "area": lambda m: m["faces"][20].update(area=m["faces"][20]["area"] * 1.5),
    "face-count": _drop_last_face,
    "vertex": lambda m: m["vertices"][7]["xyz"].__setitem__(0, m["vertices"][7]["xyz"][0] + 3.0),
    "vertex-numbering": _swap_vertices,
    "edge-length": lambda m: m["edges"][30].update(length=m["edges"][30]["length"] + 10.0),
    "edge-midpoint": lambda m: m["edges"][5]["midpoint"].__setitem__(1, m["edges"][5]["midpoint"][1] - 7.0),
    "plates": lambda m: [f.update(sources=[{"kind": "plate", "id": 999}]) for f in m["faces"]],
    "embedded-edge": _embed_a_foreign_edge,
}


@pytest.mark.parametrize("name", sorted(EDITS))
def test_gmsh_and_occ_refuse_the_same_manifest_with_the_same_words(deck, tmp_path, name):
    messages = {}
    for digest in (True, False):
        folder = _copy(deck, tmp_path, EDITS[name], digest=digest)
        manifest = manifest_mod.read(folder / "manifest.json")
        with pytest.raises(GeometryMismatchError) as exc:
            check_brep(folder / "geometry.brep", manifest)
        messages[digest] = str(exc.value)
    assert messages[True] == messages[False]
    assert "\n" not in messages[True]


def test_a_damaged_brep_with_a_matching_digest_is_refused_on_its_text(deck, tmp_path):
    folder = _copy(deck, tmp_path)
    brep = folder / "geometry.brep"
    brep.write_bytes(brep.read_bytes()[: brep.stat().st_size // 2])
    manifest = manifest_mod.read(folder / "manifest.json")
    manifest.valid_brep_sha256 = hashlib.sha256(brep.read_bytes()).hexdigest()  # a digest that lies
    with pytest.raises(BrepError, match="truncated"):
        check_brep(brep, manifest)


@pytest.mark.parametrize("fixture", ["deck_panel", "double_bottom", "warped_patch"])
def test_the_text_numbers_shapes_as_opencascade_does(repaired, fixture):
    """brep_text's walk against OCCT's own TopExp::MapShapes on the same file."""
    from OCP.BRep import BRep_Builder, BRep_Tool
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS, TopoDS_Shape
    from OCP.TopTools import TopTools_IndexedMapOfShape

    brep = repaired(fixture) / "geometry.brep"
    shape = TopoDS_Shape()
    assert BRepTools.Read_s(shape, str(brep), BRep_Builder())

    def mapped(of, kind):
        shapes = TopTools_IndexedMapOfShape()
        TopExp.MapShapes_s(of, kind, shapes)
        return shapes

    faces, edges, vertices = mapped(shape, TopAbs_FACE), mapped(shape, TopAbs_EDGE), mapped(shape, TopAbs_VERTEX)
    numbering = read_numbering(read_text(brep))
    assert (len(numbering.faces), len(numbering.edges), len(numbering.vertices)) == \
        (faces.Extent(), edges.Extent(), vertices.Extent())
    occ_xyz = np.array([[p.X(), p.Y(), p.Z()] for p in
                        (BRep_Tool.Pnt_s(TopoDS.Vertex_s(vertices.FindKey(i)))
                         for i in range(1, vertices.Extent() + 1))])
    assert np.abs(occ_xyz - numbering.vertex_xyz).max() < 1e-9
    for i in range(1, faces.Extent() + 1):
        own = mapped(faces.FindKey(i), TopAbs_EDGE)
        assert numbering.face_edges[i] == sorted(edges.FindIndex(own.FindKey(k)) for k in range(1, own.Extent() + 1))


def _modules_after(args: list[str]) -> set[str]:
    probe = ("import sys\nfrom shipcad.cli import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
             "print(' '.join(m for m in ('numpy', 'meshio', 'gmsh', 'OCP', 'metrics', 'mesher.stage', 'shipcad.repair')"
             " if m in sys.modules), file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", probe, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)
    return set(done.stderr.strip().splitlines()[-1].split()) if done.stderr.strip() else set()


def test_help_loads_no_stage_and_validate_only_the_reader():
    assert _modules_after(["--help"]) == set()
    assert _modules_after(["mesh", "--help"]) <= {"numpy", "mesher.stage", "metrics", "meshio"}
    # validate reads and checks (numpy, the kernel-free snap and duplicate steps), and loads no kernel
    loaded = _modules_after(["validate", str(ROOT / "fixtures" / "deck_panel.json"), "-q"])
    assert "numpy" in loaded and not loaded & {"OCP", "gmsh", "meshio", "metrics", "mesher.stage"}


def test_run_and_mesh_score_the_mesh_they_hold_without_the_mesh_files_reader(deck, tmp_path):
    """`shipcad run` and `shipcad mesh` score the mesh in hand: the command's process
    loads neither meshio nor the file scorer (`metrics.score`), which only `shipcad
    score` needs (meshio's import cost G1's run 0.14 s of CPU beside the kernel's loading)."""
    ran = _modules_after(["run", str(ROOT / "fixtures" / "deck_panel.json"), "-o", str(tmp_path / "run"), "-q"])
    meshed = _modules_after(["mesh", str(deck), "-o", str(tmp_path / "mesh"), "-q"])
    for loaded, out in ((ran, tmp_path / "run"), (meshed, tmp_path / "mesh")):
        assert {"numpy", "metrics", "mesher.stage"} <= loaded, loaded
        assert not loaded & {"meshio", "OCP"}, loaded
        assert (out / "mesh.vtu").stat().st_size > 0 and (out / "report.json").stat().st_size > 0
    import meshio

    assert len(meshio.read(tmp_path / "run" / "mesh.vtu").points) > 0


def test_the_reports_say_what_each_stage_cost(tmp_path):
    out = tmp_path / "deck"
    done = subprocess.run([sys.executable, "-m", "shipcad", "run", str(ROOT / "fixtures" / "deck_panel.json"),
                           "-o", str(out), "-q"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    repair = json.loads((out / "repair-report.json").read_text())["resources"]
    mesh = json.loads((out / "report.json").read_text())["resources"]
    assert {"repair.load", "repair", "write.geometry.brep", "write.geometry.step", "write.manifest.json"} <= set(repair)
    assert {"mesh.load", "mesh.check", "mesh.mesh", "score", "export.mesh.msh", "export.mesh.vtu",
            "export.mesh.bdf", "export.mesh.inp"} <= set(mesh)
    for name, cost in {**repair, **mesh}.items():
        assert cost["seconds"] >= 0 and cost["peak_rss_mb"] > 0
        assert cost["process"] in ("shipcad", "shipcad.repair", "mesher.worker"), (name, cost)
    # the repair's child, but for the kernel-free preparation the command did while the child loaded the kernel
    assert {name for name, cost in repair.items() if cost["process"] != "shipcad.repair"} == {"repair.snap",
                                                                                               "repair.layouts"}
    assert mesh["mesh.check"]["validity"] == "writer"
    # the repair holds OCP (hundreds of MB); the mesher worker does not load it
    assert mesh["mesh.mesh"]["peak_rss_mb"] < repair["repair"]["peak_rss_mb"]


@pytest.mark.parametrize("fixture, gmsh_needed", [("deck_panel", False), ("warped_patch", True)])
def test_what_the_text_cannot_measure_gmsh_does_and_both_agree_with_occ(repaired, tmp_path, fixture, gmsh_needed):
    """Planar faces bounded by lines and arcs are measured from the BREP text; warped
    faces by gmsh; either way an edited area is refused as OCP refuses it."""
    from mesher.geometry_check import check_without_occ

    folder = repaired(fixture)
    manifest = manifest_mod.read(folder / "manifest.json")
    assert check_without_occ(read_text(folder / "geometry.brep"), folder / "geometry.brep", manifest) is gmsh_needed
    edit = EDITS["area"]
    messages = {}
    for digest in (True, False):
        copy = _copy(folder, tmp_path / str(digest), edit, digest=digest)
        with pytest.raises(GeometryMismatchError) as exc:
            check_brep(copy / "geometry.brep", manifest_mod.read(copy / "manifest.json"))
        messages[digest] = str(exc.value)
    assert messages[True] == messages[False] and "face 21: area" in messages[True]


@pytest.mark.parametrize("model", ["deck_panel", "double_bottom", "warped_patch", "G1", "W1"])
def test_every_entity_measures_as_opencascade_measures_it(repaired, tmp_path, model):
    """The text (and gmsh where it must) against OCCT's own BRepGProp, entity by entity."""
    from mesher.geometry_check import measure_with_occ, measure_without_occ, read_brep

    if model in ("G1", "W1"):
        from conftest import reference_file
        from shipcad.api import repair_file

        source = reference_file(model)  # skips when ../shared/reference/ is absent
        folder = tmp_path / model
        repair_file(source, folder)
    else:
        folder = repaired(model)
    brep = folder / "geometry.brep"
    faces, edges, vertices, edges_of_face, _ = measure_without_occ(read_text(brep), brep)
    occ_faces, occ_edges, occ_vertices, occ_edges_of_face = measure_with_occ(read_brep(brep))
    # BRepGProp's default integration of a face bounded by arcs is good to about 1e-6
    # (G1's webs with half-arc holes: 6.4e-7 of the area, 4.5e-4 mm at the centroid), the
    # text's Gauss-Legendre per quarter turn to rounding; the check compares areas to 1e-5
    # (AREA_RTOL) and positions to 0.1 mm
    assert np.allclose(faces[:, 0], occ_faces[:, 0], rtol=2e-6, atol=1e-6)
    assert np.abs(faces[:, 1:] - occ_faces[:, 1:]).max() < 2e-3
    assert np.allclose(edges[:, 0], occ_edges[:, 0], rtol=1e-9, atol=1e-7)
    assert np.abs(edges[:, 1:] - occ_edges[:, 1:]).max() < 1e-6
    assert np.abs(vertices - occ_vertices).max() < 1e-9
    assert edges_of_face == occ_edges_of_face


@pytest.mark.parametrize("loosened, text_measures_it", [(2e-5, True), (0.5, False)])
def test_faces_bounded_by_slightly_loose_edges_are_measured_from_the_text(repaired, tmp_path, loosened,
                                                                           text_measures_it):
    """A fuzzy fuse leaves edges a few 1e-5 mm from their curves (the 30 x 30 grid: 14,400
    faces). Within a tenth of the check's tolerances the text measures their faces, as gmsh
    does, and the check passes without gmsh; edges far looser still go to gmsh."""
    import re

    from mesher.brep_text import face_areas_and_centroids
    from mesher.geometry_check import check_without_occ, gmsh_properties, measure_without_occ, position_tolerance

    folder = repaired("deck_panel")
    copy = tmp_path / "loose"
    shutil.copytree(folder, copy)
    brep = copy / "geometry.brep"
    data = brep.read_bytes()
    loose = re.sub(rb"(\nEd\n) *\S+( 1 1 0\n)", lambda m: m.group(1) + b" %r" % loosened + m.group(2), data)
    assert loose.count(b" %r 1 1 0\n" % loosened) > 100
    brep.write_bytes(loose)
    text = read_text(brep)
    tight = face_areas_and_centroids(text, read_numbering(text))
    assert np.isnan(tight[:, 0]).all()  # no longer tight: the text alone measured none of them
    manifest = manifest_mod.read(copy / "manifest.json")
    faces, *_, gmsh_needed = measure_without_occ(text, brep, position_tol=position_tolerance(manifest))
    assert gmsh_needed is not text_measures_it
    assert check_without_occ(text, brep, manifest) is not text_measures_it
    by_gmsh, _, _ = gmsh_properties(brep, list(range(1, len(faces) + 1)), [])
    by_gmsh = np.array([by_gmsh[t] for t in range(1, len(faces) + 1)])
    assert np.allclose(faces[:, 0], by_gmsh[:, 0], rtol=1e-6)
    assert np.abs(faces[:, 1:] - by_gmsh[:, 1:]).max() < 1e-2
