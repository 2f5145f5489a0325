"""The mesh builder's element sides, kept as keys, and its sheet neighbours, kept as
arrays (issue 10: the meshing process's peak), give what pairs of nodes and a dict of
neighbour lists gave, on meshes with quads, triangles and edges where three or four
elements meet."""
from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from mesher.build import SHEET_ANGLE, _element_normals, _sheet_neighbours, _sheets, _Shells


def _folded_mesh(seed: int):
    """Strips of quads and triangles over a crease, with extra faces standing on some
    edges (junctions of three and four elements)."""
    rng = np.random.default_rng(seed)
    nx, ny = 9, 6
    xs, ys = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="ij")
    zs = np.where(xs > 4, (xs - 4) * rng.uniform(0.0, 1.2), 0.0)  # a crease at x = 4, its angle random
    nodes = np.column_stack([xs.ravel(), ys.ravel(), zs.ravel()])
    node = np.arange(nx * ny).reshape(nx, ny)
    quads, quad_face, trias, tria_face = [], [], [], []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = node[i, j], node[i + 1, j], node[i + 1, j + 1], node[i, j + 1]
            face = 1 + i // 2 + 10 * (j // 3)
            if rng.random() < 0.3:
                trias += [[a, b, c], [a, c, d]] if rng.random() < 0.5 else [[a, c, b], [a, d, c]]
                tria_face += [face, face]
            else:
                quads.append([a, b, c, d] if rng.random() < 0.7 else [d, c, b, a])
                quad_face.append(face)
    top = len(nodes)
    extra = []
    for k, j in enumerate(rng.choice(ny - 1, size=3, replace=False).tolist()):  # faces standing up at x = 2
        a, b = node[2, j], node[2, j + 1]
        extra.append([nodes[a] + (0, 0, 1.0), nodes[b] + (0, 0, 1.0)])
        quads.append([a, b, top + 2 * k + 1, top + 2 * k])
        quad_face.append(100 + k)
    nodes = np.concatenate([nodes, np.array(extra).reshape(-1, 3)])
    q = np.array(quads, dtype=np.int64).reshape(-1, 4)
    t = np.array(trias, dtype=np.int64).reshape(-1, 3)
    return nodes, q, np.array(quad_face, dtype=np.int64), t, np.array(tria_face, dtype=np.int64)


def _pairs_and_owners(q, t):
    sides, owner = [], []
    for e, conn in enumerate(list(q) + list(t)):
        k = len(conn)
        for i in range(k):
            a, b = int(conn[i]), int(conn[(i + 1) % k])
            sides.append((min(a, b), max(a, b)))
            owner.append(e)
    return sides, owner


@pytest.mark.parametrize("seed", range(6))
def test_side_keys_give_the_elements_of_each_side(seed):
    nodes, q, qf, t, tf = _folded_mesh(seed)
    shells = _Shells(nodes, q, qf, t, tf)
    sides, owner = _pairs_and_owners(q, t)
    low, high = np.divmod(shells.side_keys, shells.key_base)
    assert list(zip(low.tolist(), high.tolist())) == sides
    assert shells.side_owner(np.arange(len(sides))).tolist() == owner
    asked = np.array(sorted(set(sides)), dtype=np.int64)[::2][:, ::-1]  # every other side, its nodes either way
    expected = defaultdict(list)
    wanted = {tuple(sorted(p)) for p in asked.tolist()}
    for side, e in zip(sides, owner):
        if side in wanted:
            expected[side].append(e)
    assert dict(shells.elements_at(asked)) == dict(expected)


@pytest.mark.parametrize("seed", range(6))
def test_sheet_neighbours_as_arrays_are_the_neighbour_lists(seed):
    nodes, q, qf, t, tf = _folded_mesh(seed)
    shells = _Shells(nodes, q, qf, t, tf)
    sides, owner = _pairs_and_owners(q, t)
    at_side = defaultdict(list)
    for side, e in zip(sides, owner):
        at_side[side].append(e)
    cos_limit = np.cos(np.radians(SHEET_ANGLE))
    found = set()
    for elements in at_side.values():  # every two elements of a side, one pair at a time
        for x in range(len(elements)):
            for y in range(x + 1, len(elements)):
                e1, e2 = elements[x], elements[y]
                f1, f2 = int(shells.face[e1]), int(shells.face[e2])
                c = float(shells.normal[e1] @ shells.normal[e2])
                if f1 != f2 and abs(c) >= cos_limit:
                    found.add((f1, f2, 1 if c > 0 else -1))
    lists = defaultdict(list)
    for f1, f2, agree in sorted(found):
        lists[f1].append((f2, agree))
        lists[f2].append((f1, agree))
    neighbours = _sheet_neighbours(shells)
    faces = sorted(set(shells.face.tolist()))
    for f in faces:
        assert neighbours.of(f) == sorted(set(lists[f]))
    assert len(found) > 0
    assert _sheets(faces, neighbours) == _sheets(faces, type("Lists", (), {"of": lambda self, f: sorted(lists[f])})())


def test_normals_in_blocks_are_the_normals_at_once(monkeypatch):
    import mesher.build as build

    nodes, q, _, t, _ = _folded_mesh(3)
    nodes = nodes + np.random.default_rng(1).normal(scale=0.05, size=nodes.shape)
    whole = _element_normals(nodes, q), _element_normals(nodes, t)
    monkeypatch.setattr(build, "NORMALS_BLOCK", 5)
    blocks = _element_normals(nodes, q), _element_normals(nodes, t)
    for a, b in zip(whole, blocks):
        assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("seed", range(4))
def test_elements_turned_keep_their_sides(seed):
    """Turned elements (`_Shells.turned`: their rows reversed in place, as the builder
    turns faces) have the same sides: the elements at a side are found as before."""
    nodes, q, qf, t, tf = _folded_mesh(seed)
    shells = _Shells(nodes, q, qf, t, tf)
    sides, _ = _pairs_and_owners(q, t)
    asked = np.array(sorted(set(sides)), dtype=np.int64)[::5]  # a few sides, as a model's beams are
    before = dict(shells.elements_at(asked))
    rng = np.random.default_rng(seed)
    q_turned, t_turned = rng.random(len(q)) < 0.5, rng.random(len(t)) < 0.5
    q[q_turned] = q[q_turned][:, ::-1]
    t[t_turned] = t[t_turned][:, ::-1]
    turned = shells.turned(q, t, q_turned, t_turned)
    assert dict(turned.elements_at(asked)) == before
    wanted = {tuple(p) for p in asked.tolist()}
    assert sum(len(v) for v in before.values()) == sum(side in wanted for side in sides)
