"""The STEP's preparation and regrouping, made cheaper (issue 10 item 4), give what the
straightforward code gave: one walk over the faces finds the inner edges and vertices,
the connected shells and the shared edges that the explorer walks and the edge-to-faces
map found, and the file regrouped a block at a time is the same whatever the block."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import FIXTURES, reference_file, square_panel


@pytest.fixture(scope="module")
def repaired(tmp_path_factory):
    from shipcad.api import load
    from shipcad.repair import repair

    cache = {}

    def get(name: str):
        if name not in cache:
            if name == "panel_with_a_stiffener_ending_inside":
                doc = square_panel()
                doc["points"].append({"id": 11, "xyz": [1200, 250, 0]})
                doc["rods"] = [{"id": 1, "points": [9, 11]}]  # ends inside the deck: an INTERNAL edge
                path = tmp_path_factory.mktemp("panel") / "panel.json"
                path.write_text(json.dumps(doc))
                model, _ = load(path)
            elif name in ("G1", "W1"):
                model, _ = load(reference_file(name))
            else:
                model, _ = load(FIXTURES / f"{name}.json")
            cache[name] = repair(model)
        return cache[name]

    return get


def _explorer_connected_groups(shape) -> list[list[int]]:
    """The connected shells as `connected_shells` found them: through OCCT's edge-to-faces map."""
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE

    from shipcad.repair.fuse import ancestors, shape_map, to_list

    faces = shape_map(shape, TopAbs_FACE)
    edge_faces = ancestors(shape, TopAbs_EDGE, TopAbs_FACE)
    parent = list(range(faces.Extent() + 1))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(1, edge_faces.Extent() + 1):
        around = [faces.FindIndex(f) for f in to_list(edge_faces.FindFromIndex(i))]
        for other in around[1:]:
            a, b = find(around[0]), find(other)
            if a != b:
                parent[max(a, b)] = min(a, b)
    groups: dict[int, list[int]] = {}
    for k in range(1, faces.Extent() + 1):
        groups.setdefault(find(k), []).append(k)
    return [groups[r] for r in sorted(groups)]


def _explorer_patches(shelled):
    """`shell_patches` as it was: every shell's faces explored for their edges, indexed in
    the shelled shape's own edge map."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FORWARD, TopAbs_REVERSED, TopAbs_SHELL
    from OCP.TopoDS import TopoDS, TopoDS_Iterator

    from shipcad.cad_export import manifold_patches
    from shipcad.repair.fuse import shape_map, sub_shapes

    edges = shape_map(shelled, TopAbs_EDGE)
    out = []
    children = TopoDS_Iterator(shelled)
    while children.More():
        shell = children.Value()
        children.Next()
        if shell.ShapeType() != TopAbs_SHELL:
            continue
        face_edges = []
        faces = TopoDS_Iterator(shell)
        while faces.More():
            found = []
            for e in sub_shapes(faces.Value(), TopAbs_EDGE):
                if e.Orientation() not in (TopAbs_FORWARD, TopAbs_REVERSED):
                    return None
                if not BRep_Tool.Degenerated_s(TopoDS.Edge_s(e)):
                    found.append(edges.FindIndex(e))
            face_edges.append(found)
            faces.Next()
        out.append(manifold_patches(face_edges))
    return out


@pytest.mark.parametrize("name", ["panel_with_a_stiffener_ending_inside", "deck_panel", "grid_4x4", "G1"])
def test_one_walk_finds_what_the_explorers_found(name, repaired):
    from OCP.TopAbs import TopAbs_FACE

    from shipcad.exchange_shells import shell_patches, shells_of_groups
    from shipcad.exchange_split import split_and_walk
    from shipcad.exchange_walk import walk_faces
    from shipcad.repair.fuse import internal_edges, internal_vertices, shape_map

    result = repaired(name)
    shape = result.shape
    walk = walk_faces(shape)
    faces = shape_map(shape, TopAbs_FACE)
    assert walk.faces.Extent() == faces.Extent() == len(result.manifest.faces)
    inner = 0
    for k in range(1, faces.Extent() + 1):
        face = faces.FindKey(k)
        for found, expected in ((walk.inner_edges.get(k, []), internal_edges(face)),
                                (walk.inner_vertices.get(k, []), internal_vertices(face))):
            assert len(found) == len(expected) and all(a.IsEqual(b) for a, b in zip(found, expected)), k
            inner += len(expected)
        entry = result.manifest.face(k)
        assert len(walk.inner_edges.get(k, [])) == len(entry.embedded_edges)
        assert len(walk.inner_vertices.get(k, [])) == len(entry.embedded_vertices)
    assert walk.inner_count == inner
    if name in ("panel_with_a_stiffener_ending_inside", "G1"):
        assert walk.inner_edges, "the model has a stiffener ending inside a plate"
    if name == "deck_panel":
        assert walk.inner_vertices, "the model has response points inside plates"
    assert walk.connected_groups() == _explorer_connected_groups(shape)

    split, origin, info, split_walk = split_and_walk(shape, result.manifest.tolerance)
    assert info["left_inside"] == 0 and (info["cut_edges"] > 0) == (inner > 0)
    assert sorted(set(origin)) == list(range(1, faces.Extent() + 1))
    groups = split_walk.connected_groups()
    assert groups == _explorer_connected_groups(split)
    shelled = shells_of_groups(split, split_walk, groups)
    patches = shell_patches(split_walk, groups)
    assert patches is not None and patches == _explorer_patches(shelled)
    if name != "panel_with_a_stiffener_ending_inside":
        assert any(len(p) > 1 for p in patches), "some shell has junctions to split at"


def test_a_face_with_an_inner_edge_has_no_patches_to_give():
    """A face holding an INTERNAL edge: the writer leaves that edge out, so the patches
    found from the BREP's edges are not the file's, and `shell_patches` says so."""
    from shipcad.exchange_shells import shell_patches
    from shipcad.exchange_walk import walk_faces
    from shipcad.repair.faces import edge, polygon_face
    from shipcad.repair.fuse import general_fuse_shapes

    face = polygon_face(np.array([[0, 0, 0], [100, 0, 0], [100, 100, 0], [0, 100, 0]], dtype=float))
    fused = general_fuse_shapes([face, edge([0, 50, 0], [60, 50, 0])], 0.0, parallel=False)
    walk = walk_faces(fused.result)
    assert walk.faces.Extent() == 1 and len(walk.inner_edges[1]) == 1
    assert not walk.all_visible and shell_patches(walk, walk.connected_groups()) is None


@pytest.mark.parametrize("block", [61, 1009])
def test_the_file_regrouped_a_block_at_a_time_is_the_same_whatever_the_block(block, repaired, tmp_path, monkeypatch):
    """Blocks smaller than a shell's record (the writer's shell of grid_4x4's connected faces
    runs over 100 lines): records cut by a block's end are carried into the next, and the
    file is the same."""
    from shipcad import exchange_step_text, outputs

    result = repaired("grid_4x4")
    taken = []
    real = exchange_step_text.regroup_shells

    def spy(*args):
        taken.append(real(*args))
        return taken[-1]

    monkeypatch.setattr(exchange_step_text, "regroup_shells", spy)
    whole = tmp_path / "whole.step"
    outputs.write_step(whole, result.shape, result.manifest, result.manifest.tolerance)
    monkeypatch.setattr(exchange_step_text, "BLOCK", block)
    in_blocks = tmp_path / "blocks.step"
    outputs.write_step(in_blocks, result.shape, result.manifest, result.manifest.tolerance)
    assert taken == [True, True]
    assert in_blocks.read_bytes() == whole.read_bytes()
    text = whole.read_bytes()
    assert max(len(r) for r in text.split(b";\n") if b"OPEN_SHELL" in r) > 61
