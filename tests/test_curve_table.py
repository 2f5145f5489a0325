"""The whole model's curve mesh read in bulk (mesher.engines.gmsh.curve_table) is, entity
by entity, what gmsh's per-entity calls give; where its checks fail it is read entity by
entity; and with the whole model dropped before the face groups (own models) the mesh
is the one the whole model gives, byte for byte."""
from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mesher import manifest as manifest_mod  # noqa: E402
from mesher.engines.base import MeshOptions  # noqa: E402
from mesher.engines.gmsh import curve_table, groups  # noqa: E402
from mesher.engines.gmsh.generate import generate_1d  # noqa: E402
from mesher.engines.gmsh.run import settings_of  # noqa: E402
from mesher.engines.gmsh.session import Session, import_brep  # noqa: E402
from mesher.engines.gmsh.settings import PP  # noqa: E402
from mesher.run import mesh_folder  # noqa: E402

gmsh = pytest.importorskip("gmsh")


def same_entity(a: curve_table.CurveTable, b: curve_table.CurveTable, key) -> bool:
    na, nb = a.entity_nodes(*key), b.entity_nodes(*key)
    ea, eb = a.entity_elements(*key), b.entity_elements(*key)
    return (all(np.array_equal(x, y) and x.dtype == y.dtype for x, y in zip(na, nb)) and ea[0] == eb[0]
            and all(np.array_equal(x, y) for x, y in zip(ea[1], eb[1]))
            and all(np.array_equal(x, y) for x, y in zip(ea[2], eb[2])))


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom"])
def test_bulk_reading_is_the_per_entity_reading(repaired, name):
    folder = repaired(name)
    manifest = manifest_mod.read(folder / "manifest.json")
    settings = settings_of(MeshOptions(), PP)
    with Session(1):
        import_brep(folder / "geometry.brep")
        opts, _ = settings.gmsh_options(len(manifest.faces), in_groups=True)
        generate_1d(opts, settings, manifest.sizes.target_size)
        bulk = curve_table.read_bulk()
        one_by_one = curve_table.read_by_entity()
        n_curves = len(gmsh.model.getEntities(1))
    assert bulk is not None and not bulk.by_entity and one_by_one.by_entity
    assert set(bulk.nodes) == set(one_by_one.nodes) and len(bulk.nodes) > n_curves > 50
    assert all(same_entity(bulk, one_by_one, key) for key in one_by_one.nodes)
    with_mesh = [key for key in bulk.nodes if key[0] == 1 and bulk.entity_elements(*key)[0]]
    assert len(with_mesh) == n_curves  # every curve is meshed: none left to the unmeshed path


def test_a_failed_check_reads_entity_by_entity(repaired, monkeypatch):
    folder = repaired("deck_panel")
    manifest = manifest_mod.read(folder / "manifest.json")
    settings = settings_of(MeshOptions(), PP)
    real_runs = curve_table._runs
    monkeypatch.setattr(curve_table, "_runs", lambda pairs, at_vertex: real_runs(pairs, at_vertex)[1:])  # lose a run
    with Session(1):
        import_brep(folder / "geometry.brep")
        opts, _ = settings.gmsh_options(len(manifest.faces), in_groups=True)
        generate_1d(opts, settings, manifest.sizes.target_size)
        assert curve_table.read_bulk() is None
        table = curve_table.read()
    assert table.by_entity


def test_groups_in_own_models_after_the_whole_model_is_dropped(repaired, monkeypatch):
    """Own models (here on a fixture) drop the whole model before the children start:
    the children turn their elements themselves, the curve mesh comes from the table,
    and the mesh is the one of cutting the whole model down, byte for byte."""
    from mesher.engines.gmsh import group_model

    folder = repaired("double_bottom")
    monkeypatch.setattr(groups, "MIN_FACES_PER_GROUP", 6)
    cut = mesh_folder(folder, isolated=False)
    dropped = []
    real_drop = group_model.drop_whole_model

    def drop(models, curves, *rest):
        real_drop(models, curves, *rest)
        dropped.append(len(gmsh.model.getEntities()))

    monkeypatch.setattr(group_model, "OWN_MODEL_FACES", 0)
    monkeypatch.setattr(importlib.import_module("mesher.engines.gmsh.run"), "drop_whole_model", drop)
    own = mesh_folder(folder, isolated=False)
    assert own.stats["group_model"] == "own" and cut.stats["group_model"] == "cut"
    assert dropped == [0]  # nothing left of the whole model while the children meshed
    assert own.stats["face_groups"] == cut.stats["face_groups"] > 3
    for name in ("nodes", "quads", "trias", "beams", "quad_face", "tria_face"):
        assert getattr(own.mesh, name).tobytes() == getattr(cut.mesh, name).tobytes(), name
    assert own.mesh.point_nodes == cut.mesh.point_nodes


def test_entity_spans_answer_as_the_dicts_they_replace():
    import numpy as np
    import pytest

    from mesher.engines.gmsh.curve_table import EntitySpans, spans_of

    dims = np.array([0, 0, 1, 1, 1])
    tags = np.array([7, 3, 12, 5, 9])
    values = np.arange(20).reshape(5, 4)
    nodes = EntitySpans(dims, tags, values)
    as_dict = {(int(d), int(t)): tuple(v) for d, t, v in zip(dims, tags, values.tolist())}
    assert dict(nodes) == as_dict and list(nodes) == list(as_dict)  # build order, as the dict's
    assert all(nodes[k] == v for k, v in as_dict.items())
    assert (1, 7) not in nodes and (0, 7) in nodes and "x" not in nodes
    with pytest.raises(KeyError):
        nodes[1, 3]
    keys = [(1, 9), (0, 3), (1, 12)]
    assert spans_of(nodes, keys).tolist() == [list(as_dict[k]) for k in keys]
    assert spans_of(as_dict, keys).tolist() == [list(as_dict[k]) for k in keys]
    assert nodes.holds_all(keys) and not nodes.holds_all(keys + [(0, 12)]) and nodes.holds_all([])
    with pytest.raises(KeyError):
        nodes.rows([(0, 12)])
    listed = EntitySpans(dims, tags, np.arange(25).reshape(5, 5), present=[True, True, False, True, True], listed=True)
    assert listed[1, 12] == [] and listed[0, 7] == [(0, 1, 2, 3, 4)]
    values5, present = listed.rows([(1, 12), (1, 5)])
    assert values5.tolist() == [[10, 11, 12, 13, 14], [15, 16, 17, 18, 19]] and present.tolist() == [False, True]
    empty = EntitySpans(np.zeros(0), np.zeros(0), np.zeros((0, 4)))
    assert len(empty) == 0 and (0, 1) not in empty and empty.holds_all([])
