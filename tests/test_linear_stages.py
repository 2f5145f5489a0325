"""The rewrites that keep stages linear give what the straightforward code gave
(issue 10 item 4): the msh writer's node blocks, the outline eta of the meshing order,
the manifest's dict, a heap frozen for the rest of a command."""
from __future__ import annotations

import dataclasses
import gc
import json

import numpy as np
import pytest

from mesher import manifest as manifest_mod
from mesher.export.msh import _nodes_by_owner


def test_nodes_by_owner_is_the_scan_per_entity():
    rng = np.random.default_rng(7)
    for _ in range(100):
        entities = int(rng.integers(1, 40))
        owner = rng.integers(0, entities, size=int(rng.integers(0, 2000)))
        got = _nodes_by_owner(owner, entities)
        assert [k for k, _ in got] == list(range(entities))
        for k, ids in got:
            assert np.array_equal(ids, np.flatnonzero(owner == k))


@pytest.mark.parametrize("fixture", ["deck_panel", "warped_patch"])
def test_outline_etas_in_one_call_are_each_faces_own(repaired, fixture):
    """The meshing order's eta of every face at once, against geom.outline_eta face by face."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopoDS import TopoDS_Shape

    from shipcad.geom import outline_eta
    from shipcad.repair.describe import _outline_corners, outline_etas
    from shipcad.repair.fuse import shape_map

    shape = TopoDS_Shape()
    assert BRepTools.Read_s(shape, str(repaired(fixture) / "geometry.brep"), BRep_Builder())
    faces = shape_map(shape, TopAbs_FACE)
    shapes = [faces.FindKey(i) for i in range(1, faces.Extent() + 1)]
    one_call = outline_etas(shapes)
    for face, eta in zip(shapes, one_call):
        corners = _outline_corners(face)
        alone = None if corners is None else outline_eta(corners)
        assert eta == alone
    manifest = manifest_mod.read(repaired(fixture) / "manifest.json")
    assert [None if e is None else round(e, 6) for e in one_call] == [f.eta for f in manifest.faces]


def test_the_manifests_dict_is_asdicts(repaired):
    manifest = manifest_mod.read(repaired("deck_panel") / "manifest.json")
    assert manifest.to_dict() == dataclasses.asdict(manifest)
    assert json.dumps(manifest.to_dict()) == json.dumps(dataclasses.asdict(manifest))
    assert manifest.dumps() == (repaired("deck_panel") / "manifest.json").read_text()


def test_a_frozen_heap_is_out_of_the_collectors_scans():
    from mesher.resources import freeze_long_lived

    kept = [[i] for i in range(1000)]
    try:
        freeze_long_lived()
        assert gc.get_freeze_count() >= len(kept)
    finally:
        gc.unfreeze()


def test_mesh_folder_takes_the_manifest_already_read(repaired):
    from mesher.run import mesh_folder

    folder = repaired("warped_patch")
    manifest = manifest_mod.read(folder / "manifest.json")
    given = mesh_folder(folder, manifest=manifest, isolated=False)
    read = mesh_folder(folder, isolated=False)
    for name in ("nodes", "quads", "trias", "beams"):
        assert np.array_equal(getattr(given.mesh, name), getattr(read.mesh, name))
