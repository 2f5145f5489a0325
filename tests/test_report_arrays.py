"""report.html's arrays and placements, worked out faster than the plain way and found
equal to it: the plates' outline edges (one sort of a packed key, or three sort keys
where the key would not fit), and the repair's items placed from a manifest gathered only
when an item asks."""
from __future__ import annotations

import base64
import zlib

import numpy as np
import pytest

from mesher.manifest import FaceEntry, Manifest, MeshSizes, Source, VertexEntry
from mesher.report import arrays
from mesher.report.content import repair_items


def _outline_by_hand(quads, trias, group) -> list[tuple[int, int]]:
    """Each element edge used once, or by elements of different groups, sorted."""
    owners: dict[tuple[int, int], set[int]] = {}
    uses: dict[tuple[int, int], int] = {}
    for k, cell in enumerate(list(quads) + list(trias)):
        for a, b in zip(cell, np.roll(cell, -1)):
            key = (int(min(a, b)), int(max(a, b)))
            owners.setdefault(key, set()).add(int(group[k]))
            uses[key] = uses.get(key, 0) + 1
    return sorted(key for key in uses if uses[key] == 1 or len(owners[key]) > 1)


def _grid(nx: int, ny: int, rng, first_node: int = 0):
    """A grid of quads, some split into two triangles, in random groups of rows."""
    ids = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1) + first_node
    quads, trias = [], []
    for j in range(ny):
        for i in range(nx):
            a, b, c, d = ids[j, i], ids[j, i + 1], ids[j + 1, i + 1], ids[j + 1, i]
            if rng.random() < 0.2:
                trias += [(a, b, c), (a, c, d)]
            else:
                quads.append((a, b, c, d))
    quads = np.array(quads, dtype=np.int64).reshape(-1, 4)
    trias = np.array(trias, dtype=np.int64).reshape(-1, 3)
    group = rng.integers(0, 4, size=len(quads) + len(trias))
    return quads, trias, group


@pytest.mark.parametrize("seed", range(6))
def test_the_outline_is_the_edges_used_once_or_by_two_plates(seed):
    rng = np.random.default_rng(seed)
    quads, trias, group = _grid(7, 5, rng)
    got = arrays.outline_edges(quads, trias, group)
    assert got.dtype == np.int64 and got.shape[1] == 2
    assert [tuple(map(int, row)) for row in got] == _outline_by_hand(quads, trias, group)


def test_node_numbers_too_large_for_one_key_are_sorted_by_three():
    rng = np.random.default_rng(7)
    quads, trias, group = _grid(6, 4, rng, first_node=3_000_000_000)  # (3e9)^2 x groups > 2^63
    got = arrays.outline_edges(quads, trias, group)
    assert [tuple(map(int, row)) for row in got] == _outline_by_hand(quads, trias, group)
    small = arrays.outline_edges(quads - 3_000_000_000, trias - 3_000_000_000, group)
    assert np.array_equal(got - 3_000_000_000, small)


def test_no_elements_no_outline_and_one_element_its_sides():
    assert arrays.outline_edges(np.zeros((0, 4), np.int64), np.zeros((0, 3), np.int64), np.zeros(0)).shape == (0, 2)
    got = arrays.outline_edges(np.array([[0, 1, 2, 3]]), np.zeros((0, 3), np.int64), np.array([0]))
    assert got.tolist() == [[0, 1], [0, 3], [1, 2], [2, 3]]


def test_a_packed_array_opens_with_zlib_to_its_bytes():
    values = np.arange(-5, 100_000, 7, dtype=np.int64)
    raw = zlib.decompress(base64.b64decode(arrays.pack(values, "i4")))
    assert np.array_equal(np.frombuffer(raw, dtype="<i4"), values.astype(np.int32))


class _Untouchable(Manifest):
    """A manifest whose entities may not be read (a repair with nothing to place)."""

    def __getattribute__(self, name):
        if name in ("vertices", "faces", "edges"):
            raise AssertionError(f"the manifest's {name} were read with nothing to place")
        return super().__getattribute__(name)


def _manifest(cls=Manifest):
    faces = [FaceEntry(index=k, sources=[Source("plate", 4)], role="regular", thickness=10.0, target_size=100.0,
                       order=k, area=area, centroid=centroid)
             for k, area, centroid in ((1, 4.0, [1.0, 1.0, 0.0]), (2, 12.0, [5.0, 1.0, 0.0]))]
    vertices = [VertexEntry(index=1, xyz=[0.0, 0.0, 0.0], sources=[Source("point", 117)])]
    return cls(units="mm", tolerance=1.0, sizes=MeshSizes(target_size=100.0, min_size=10.0, max_size=200.0),
               faces=faces, edges=[], vertices=vertices, model="m")


def test_a_repair_with_nothing_to_place_reads_no_entity_of_the_manifest():
    repair = {"fixes": [], "warnings": [], "short_edges": {"edges": []}, "sharp_corners": {"corners": []}}
    assert repair_items(repair, _manifest(_Untouchable)) == []


def test_the_items_are_placed_at_the_mean_of_their_entities():
    repair = {"fixes": [{"kind": "snap", "entities": ["Points 117", "Surfaces 4"], "distance": 0.5}],
              "warnings": ["Surfaces 4: overlaps", "Rod 9: nowhere"]}
    items = repair_items(repair, _manifest())
    # the point (weight 1) and the plate's two faces (weights 4 and 12, by area)
    assert items[0]["xyz"] == [round((0 + 4 * 1 + 12 * 5) / 17, 3), round((0 + 4 + 12) / 17, 3), 0.0]
    assert items[0]["text"] == "snap: Points 117, Surfaces 4 (0.5 mm)"
    assert items[1]["xyz"] == [4.0, 1.0, 0.0]
    assert items[2]["xyz"] is None
