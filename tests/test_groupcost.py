"""What a face group's child and the meshing process read in arrays instead of entity by
entity (issue 10, linear scaling) gives what the entity-by-entity reading gave: the bulk
curve table with the curves' ends known (no boundary asked of gmsh), each curve's nodes
in order along it (`curve_table.node_rows`), the plates' nodes of `build_mesh`; and the
meshing process keeps its job's objects out of the garbage collector's scans."""
from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mesher import manifest as manifest_mod  # noqa: E402
from mesher.build import plate_source  # noqa: E402
from mesher.engines.base import MeshOptions  # noqa: E402
from mesher.engines.gmsh import curve_table  # noqa: E402
from mesher.engines.gmsh.generate import generate_1d  # noqa: E402
from mesher.engines.gmsh.group_model import curve_ends_of  # noqa: E402
from mesher.engines.gmsh.match import match_entities, read_topology  # noqa: E402
from mesher.engines.gmsh.run import settings_of  # noqa: E402
from mesher.engines.gmsh.session import Session, import_brep  # noqa: E402
from mesher.engines.gmsh.settings import PP  # noqa: E402
from mesher.run import mesh_folder  # noqa: E402

gmsh = pytest.importorskip("gmsh")


def curves_meshed(folder: Path):
    """A gmsh session (to be closed by the caller) holding the folder's BREP with its
    curves meshed, and the curves' ends from the topology."""
    manifest = manifest_mod.read(folder / "manifest.json")
    settings = settings_of(MeshOptions(), PP)
    session = Session(1).__enter__()
    import_brep(folder / "geometry.brep")
    ents = match_entities(manifest)
    ends = curve_ends_of(ents, read_topology(ents, manifest))
    opts, _ = settings.gmsh_options(len(manifest.faces), in_groups=True)
    generate_1d(opts, settings, manifest.sizes.target_size)
    return session, ends


def same_tables(a: curve_table.CurveTable, b: curve_table.CurveTable) -> bool:
    if set(a.nodes) != set(b.nodes):
        return False
    for key in b.nodes:
        na, nb = a.entity_nodes(*key), b.entity_nodes(*key)
        ea, eb = a.entity_elements(*key), b.entity_elements(*key)
        if not (all(np.array_equal(x, y) for x, y in zip(na, nb)) and ea[0] == eb[0]
                and all(np.array_equal(x, y) for x, y in zip(ea[1] + ea[2], eb[1] + eb[2]))):
            return False
    return True


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom", "warped_patch"])
def test_known_curve_ends_give_the_per_entity_table_without_asking_gmsh(repaired, name, monkeypatch):
    session, ends = curves_meshed(repaired(name))
    try:
        one_by_one = curve_table.read_by_entity()
        arrays_used = []
        real = curve_table._each_curve_its_run
        monkeypatch.setattr(curve_table, "_each_curve_its_run", lambda *a: arrays_used.append(real(*a)) or arrays_used[-1])

        def no_boundaries(*args, **kwargs):
            raise AssertionError("gmsh was asked for a curve's boundary")

        monkeypatch.setattr(gmsh.model, "getBoundary", no_boundaries)
        bulk = curve_table.read_bulk(ends)
    finally:
        session.__exit__(None, None, None)
    assert bulk is not None and not bulk.by_entity
    assert arrays_used and arrays_used[0] is not None and len(arrays_used[0][0]) == len(ends) > 50  # a row per curve
    assert same_tables(bulk, one_by_one)


def test_a_wrong_curve_end_leaves_it_to_the_walk_and_the_table_is_right(repaired):
    session, ends = curves_meshed(repaired("deck_panel"))
    try:
        one_by_one = curve_table.read_by_entity()
        curve = sorted(ends)[len(ends) // 2]
        other = next(v for c in sorted(ends) for v in ends[c] if v not in ends[curve])
        wrong = {**ends, curve: (other,) + tuple(ends[curve][1:])}
        table = curve_table.read(wrong)
    finally:
        session.__exit__(None, None, None)
    assert table.by_entity
    assert same_tables(table, one_by_one)


def test_node_rows_are_each_curve_s_nodes_along_it(repaired):
    session, ends = curves_meshed(repaired("double_bottom"))
    try:
        table = curve_table.read(ends)
        keys = [(0, v) for _, v in gmsh.model.getEntities(0)][::3] + [(1, c) for _, c in gmsh.model.getEntities(1)]
        rows, counts = curve_table.node_rows(table, keys)
        expected = []
        for dim, tag in keys:
            tags, _, params = gmsh.model.mesh.getNodes(dim, tag, includeBoundary=False, returnParametricCoord=dim == 1)
            tags = np.asarray(tags)
            expected.append(tags[np.argsort(params, kind="stable")] if dim == 1 else tags)
    finally:
        session.__exit__(None, None, None)
    assert counts.tolist() == [len(e) for e in expected]
    assert np.array_equal(table.node_tags[rows], np.concatenate(expected))
    assert sum(len(e) > 1 for e in expected) > 20  # curves with several inner nodes were ordered


def test_ranges_are_the_rows_of_every_span():
    assert curve_table.ranges(np.array([5, 0, 9, 2]), np.array([8, 0, 10, 4])).tolist() == [5, 6, 7, 9, 2, 3]
    assert curve_table.ranges(np.zeros(0, np.int64), np.zeros(0, np.int64)).tolist() == []


def test_plate_sides_are_found_among_each_plate_s_own_nodes(repaired):
    """`build_mesh`'s plate nodes (one sort of (plate, node) keys) are the nodes of each
    plate's elements: the plate sides it gives are the ones a set per plate gives."""
    folder = repaired("deck_panel")
    manifest = manifest_mod.read(folder / "manifest.json")
    mesh = mesh_folder(folder, isolated=False).mesh
    plate_of = {f.index: plate_source(f) for f in manifest.faces}
    nodes_of = defaultdict(set)
    for conn, faces in ((mesh.quads, mesh.quad_face), (mesh.trias, mesh.tria_face)):
        for row, f in zip(conn.tolist(), faces.tolist()):
            nodes_of[plate_of[f]].update(row)
    tol = max(float(manifest.tolerance), 1e-3) + 1e-6
    expected = {}
    for plate in manifest.plates:
        ids = np.array(sorted(nodes_of.get(plate.id, ())), dtype=np.int64)
        corners = np.asarray(plate.corners, float)
        for k in range(len(corners)):
            p0, p1 = corners[k], corners[(k + 1) % len(corners)]
            seg = p1 - p0
            s = np.clip((mesh.nodes[ids] - p0) @ seg / float(seg @ seg), 0.0, 1.0)
            hit = ids[np.linalg.norm(mesh.nodes[ids] - (p0 + s[:, None] * seg), axis=1) <= tol]
            if len(hit):
                expected[(plate.id, k + 1)] = hit.tolist()
    assert {key: ids.tolist() for key, ids in mesh.plate_sides.items()} == expected
    assert len(expected) >= 2 * len(manifest.plates)


def test_the_meshing_process_reads_its_job_with_its_objects_frozen(repaired):
    """`mesher.worker.read_job`: the same job, its objects kept out of later full scans."""
    folder = repaired("deck_panel")
    script = (
        "import gc, io, pickle, sys\n"
        "from mesher import manifest, worker\n"
        f"man = manifest.read({str(folder / 'manifest.json')!r})\n"
        "job = {'manifest': man, 'brep': 'x'}\n"
        "before = gc.get_freeze_count()\n"
        "got = worker.read_job(io.BytesIO(pickle.dumps(job)))\n"
        "print(before, gc.get_freeze_count() > len(man.faces), gc.isenabled(),"
        " pickle.dumps(got['manifest']) == pickle.dumps(man))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["0", "True", "True", "True"]
