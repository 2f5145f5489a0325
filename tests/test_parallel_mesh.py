"""Faces meshed in groups in forked children (mesher.engines.gmsh.groups): the curves
once, the groups at most --jobs at a time; the bytes do not depend on --jobs, the groups
meet node for node, a failing group falls back, a crashing one is named."""
from __future__ import annotations

import importlib
import os
import subprocess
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
from mesher.backends import MesherCrashError, MeshingError  # noqa: E402
from mesher.engines.gmsh import groups  # noqa: E402
from mesher.engines.gmsh.settings import PP, PP_FACE_LIMIT  # noqa: E402
from mesher.run import mesh_folder  # noqa: E402

gmsh_run = importlib.import_module("mesher.engines.gmsh.run")  # the module (the package exports its function)

pytestmark = pytest.mark.skipif(not groups.can_fork(), reason="face groups need fork (Linux)")


def mesh_here(folder, **kwargs):
    return mesh_folder(folder, isolated=False, **kwargs)


@pytest.fixture
def small_groups(monkeypatch):
    """Groups of 6 faces, so that even a fixture has many."""
    monkeypatch.setattr(groups, "MIN_FACES_PER_GROUP", 6)


@pytest.fixture
def own_models(monkeypatch):
    """Each group in a model of its own, as on large models, even on a fixture."""
    from mesher.engines.gmsh import group_model

    monkeypatch.setattr(group_model, "OWN_MODEL_FACES", 0)


def same_mesh(a, b) -> None:
    for name in ("nodes", "quads", "trias", "beams", "quad_group", "tria_group", "beam_group", "quad_face"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.point_nodes == b.point_nodes
    assert {k: v.tobytes() for k, v in a.line_edges.items()} == {k: v.tobytes() for k, v in b.line_edges.items()}


def test_face_groups_depend_on_the_model_only(repaired):
    man = manifest_mod.read(repaired("double_bottom") / "manifest.json")
    g = groups.face_groups(man)
    assert [f for grp in g for f in grp] == [f.index for f in man.faces]
    assert max(map(len, g)) - min(map(len, g)) <= 1
    assert len(g) <= groups.MAX_GROUPS


def test_groups_in_own_models_are_bounded_in_faces(repaired):
    """A child's memory grows with its group's faces, so where every group has a model of
    its own a large model gets more groups rather than larger ones; a model of up to
    64 x 128 faces is grouped as before."""
    from types import SimpleNamespace

    large = SimpleNamespace(faces=[SimpleNamespace(index=i) for i in range(1, 54_724)])  # the 30 x 30 grid's faces
    cut = groups.face_groups(large)
    own = groups.face_groups(large, own_models=True)
    assert len(cut) == groups.MAX_GROUPS and max(map(len, cut)) > groups.MAX_OWN_MODEL_GROUP
    assert [f for grp in own for f in grp] == [f.index for f in large.faces]
    assert max(map(len, own)) <= groups.MAX_OWN_MODEL_GROUP and min(map(len, own)) >= groups.MIN_FACES_PER_GROUP
    assert len(own) == -(-len(large.faces) // groups.MAX_OWN_MODEL_GROUP)
    man = manifest_mod.read(repaired("double_bottom") / "manifest.json")
    assert groups.face_groups(man, own_models=True) == groups.face_groups(man)


def test_mesh_is_the_same_for_any_number_of_jobs(repaired, small_groups):
    folder = repaired("double_bottom")
    one = mesh_here(folder, jobs=1)
    three = mesh_here(folder, jobs=3)
    assert one.stats["face_groups"] > 5 and one.stats["jobs"] == 1 and three.stats["jobs"] == 3
    same_mesh(one.mesh, three.mesh)


def test_groups_meet_node_for_node(repaired, small_groups):
    folder = repaired("deck_panel")
    man = manifest_mod.read(folder / "manifest.json")
    result = mesh_here(folder, jobs=2)
    m = result.mesh
    assert result.stats["face_groups"] > 3
    c = metrics.check_conformity(m.nodes, m.quads, m.trias, beams=m.beams)
    assert c["hanging_nodes"] == 0 and c["duplicate_nodes"] == 0 and c["beams_off_shell_nodes"] == 0
    assert checks.divisions(m, man)["violations"] == 0
    meshed = set(np.unique(np.concatenate([m.quad_face, m.tria_face]))) if len(m.tria_face) else set(m.quad_face)
    assert meshed == {f.index for f in man.faces}
    # the same faces meshed all at once in this process: the same curves, about the same mesh
    whole = mesh_here(folder, extra={"grouped": 0}).mesh
    assert "face_groups" not in mesh_here(folder, extra={"grouped": 0}).stats
    assert abs(m.n_shells - whole.n_shells) <= 0.05 * whole.n_shells
    area = metrics.quality_summary(m.nodes, m.quads, m.trias)
    assert area["tau"] >= 95


def test_a_failing_group_is_meshed_again_with_the_fallback(repaired, small_groups, monkeypatch):
    real = gmsh_run.generate_group_2d

    def mesh_group(opts, settings, fallback, *rest):  # runs in the group's child
        import gmsh

        visible = {t for _, t in gmsh.model.getEntities(2) if gmsh.model.getVisibility(2, t)}
        if not fallback and visible & first_tags:
            raise Exception("simulated gmsh failure")
        return real(opts, settings, fallback, *rest)

    from mesher.engines.gmsh import match

    real_match = match.match_entities
    first_tags: set[int] = set()

    first_face: list[int] = []

    def remember_tags(manifest, *read):  # the group holding the manifest's first face fails once
        ents = real_match(manifest, *read)
        first_face.append(min(ents.face_tag))
        first_tags.add(ents.face_tag[first_face[0]])
        return ents

    monkeypatch.setattr(gmsh_run, "match_entities", remember_tags)
    monkeypatch.setattr(gmsh_run, "generate_group_2d", mesh_group)
    # the structured faces on planes in groups too (the first face is one): not meshed in this process
    result = mesh_here(repaired("deck_panel"), jobs=2, extra={"transfinite_here": 0})
    notes = [m for m in result.messages if m.startswith("face group ")]
    assert len(notes) == 1 and f"(faces {first_face[0]}-" in notes[0] and "fell back" in notes[0], result.messages
    assert len(result.mesh.quads) > 0


def test_a_crashing_group_is_named(repaired, small_groups, monkeypatch):
    def crash(opts, settings, fallback, *rest):  # runs in the group's child
        import faulthandler

        faulthandler.disable()  # no Python traceback dump on the test's stderr
        os.abort()

    monkeypatch.setattr(gmsh_run, "generate_group_2d", crash)
    with pytest.raises(MesherCrashError, match=r"face group \d+ crashed \(SIGABRT\)"):
        mesh_here(repaired("deck_panel"), jobs=2)
    assert not [p for p in os.listdir("/proc") if p.isdigit() and _is_zombie_child(int(p))]


def _is_zombie_child(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    return fields.get("PPid", "").strip() == str(os.getpid()) and fields.get("State", "").strip().startswith("Z")


def test_packing_of_parallelograms_stays_on_large_models_in_groups():
    opts, notes = PP.gmsh_options(PP_FACE_LIMIT + 1, in_groups=True)
    assert opts["Mesh.Algorithm"] == 9 and not notes
    opts, notes = PP.gmsh_options(PP_FACE_LIMIT + 1)
    assert opts["Mesh.Algorithm"] == 8 and notes


def test_cli_jobs_gives_the_same_files(repaired, tmp_path):
    folder = repaired("warped_patch")
    outs = []
    for jobs in ("1", "2"):
        out = tmp_path / f"jobs{jobs}"
        proc = subprocess.run([sys.executable, "-m", "shipcad", "mesh", str(folder), "-o", str(out), "-q",
                               "--jobs", jobs], capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode in (0, 3), proc.stderr
        outs.append(out)
    for name in ("mesh.msh", "mesh.bdf", "mesh.inp", "mesh.vtu"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


def test_cli_refuses_jobs_zero(repaired, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "shipcad", "mesh", str(repaired("deck_panel")), "-o",
                           str(tmp_path / "o"), "--jobs", "0"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "--jobs" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom"])
def test_a_group_in_a_model_of_its_own_is_the_group_cut_from_the_whole(repaired, small_groups, own_models,
                                                                        monkeypatch, name):
    """Each child reads a BREP of its faces alone into a model of its own
    (group_model): the mesh is the one the whole model cut down to the group gives,
    byte for byte (the same tags, curve order, curve history and node numbers)."""
    folder = repaired(name)
    own = mesh_here(folder, jobs=2)
    assert own.stats["group_model"] == "own" and own.stats["face_groups"] > 3
    assert own.stats["group_setup_seconds_max"] > 0 and own.stats["group_uss_mb_max"] > 0
    assert own.stats["whole_model"] == "curves"
    monkeypatch.setattr(gmsh_run, "group_models", lambda *args, **kwargs: None)
    monkeypatch.setattr("mesher.engines.gmsh.curves_model.CURVES_ONLY", False)  # cut from the whole file's model
    cut = mesh_here(folder, jobs=2)
    assert cut.stats["group_model"] == "cut"
    same_mesh(own.mesh, cut.mesh)


def test_a_group_whose_model_cannot_be_made_is_named(repaired, small_groups, own_models, monkeypatch):
    def broken(models, faces):  # runs in the group's child
        raise RuntimeError("no sub-BREP")

    monkeypatch.setattr(groups, "load_group_model", broken)
    with pytest.raises(MeshingError, match=r"^the meshing of face group \d+ failed: RuntimeError: no sub-BREP$"):
        mesh_here(repaired("deck_panel"), jobs=2)


def test_a_group_whose_curves_are_copied_is_the_same(repaired, small_groups, own_models, monkeypatch):
    """Where the child's own curve mesh differs from the whole model's, the whole model's
    is copied into it node for node instead of renumbered: the same mesh."""
    from mesher.engines.gmsh import group_model

    folder = repaired("double_bottom")
    renumbered = mesh_here(folder, jobs=2)
    assert renumbered.stats["group_model"] == "own"
    monkeypatch.setattr(group_model, "renumber_like", lambda *args: False)
    copied = mesh_here(folder, jobs=2)
    same_mesh(renumbered.mesh, copied.mesh)


def test_small_models_cut_the_whole_model_down(repaired, small_groups):
    """Below `OWN_MODEL_FACES` faces cutting is the cheaper way (and gives the same mesh)."""
    result = mesh_here(repaired("deck_panel"), jobs=2)
    assert result.stats["group_model"] == "cut"


def test_a_group_model_takes_its_curves_and_faces_in_order(repaired, small_groups, own_models, monkeypatch,
                                                          tmp_path):
    """A group's own model numbers its curves and faces in the sub-BREP's order: its tags
    are taken so, every curve checked by its vertices and every face by its curves, and
    only the vertices are matched by position. Matching everything by position (the way
    taken where a check fails) gives the same mesh."""
    from mesher.engines.gmsh import group_model

    folder = repaired("double_bottom")
    calls = tmp_path / "by_position.txt"
    real = group_model._by_position

    def counted(models, dim, mine, wanted):  # runs in the groups' children: their calls are written down
        with open(calls, "a") as out:
            out.write(f"{dim}\n")
        return real(models, dim, mine, wanted)

    monkeypatch.setattr(group_model, "_by_position", counted)
    in_order = mesh_here(folder, jobs=2)
    by_position = calls.read_text().split()
    assert in_order.stats["group_model"] == "own" and in_order.stats["face_groups"] > 3
    assert by_position == ["0"] * in_order.stats["face_groups"]  # the vertices alone, once per group
    monkeypatch.setattr(group_model, "_in_order", lambda *args, **kwargs: None)
    matched = mesh_here(folder, jobs=2)
    same_mesh(in_order.mesh, matched.mesh)


@pytest.mark.parametrize("target", [
    {1: 2, 2: 3, 3: 1, 4: 4},          # a cycle and an entity that stays
    {1: 9, 2: 1, 3: 2, 4: 3},          # a chain out to a free tag
    {1: 2, 2: 1, 3: 4, 4: 3},          # two cycles
    {1: 7, 2: 8, 3: 5, 4: 6},          # all to tags not held
])
def test_entities_get_their_new_tags_whatever_the_cycles(target):
    import gmsh

    from mesher.engines.gmsh.group_model import _set_tags

    gmsh.initialize([], readConfigFiles=False, run=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("tags")
        for k in range(1, 5):
            gmsh.model.occ.addPoint(float(k), 0.0, 0.0, tag=k)
        gmsh.model.occ.synchronize()
        _set_tags(0, target)
        tags = sorted(t for _, t in gmsh.model.getEntities(0))
        assert tags == sorted(target.values())
        for old, new in target.items():  # point k sat at x = k
            assert gmsh.model.getValue(0, new, []).tolist() == [float(old), 0.0, 0.0]
    finally:
        gmsh.finalize()
