"""The whole model's mesh on its vertices and curves, read in a few bulk calls (`read`).

gmsh's per-entity calls (`getNodes(1, c)`, `getElements(1, c)`) cost about 0.1 ms each
in the Python API, so reading a 30 x 30 grid's 130,000 curves and 74,000 vertices one
by one took over 10 s; the bulk calls (`getNodes(1, -1)`, `getElements(1, -1)`) take a
fraction of a second. They list the entities' nodes and elements one entity after the
other, in `getEntities` order, without saying where one entity ends, so `read` finds the
ends itself:

- a curve's line elements, in the order gmsh made them, follow one another along it:
  each shares an inner node of the curve with the next. Where two consecutive elements
  share no node that is not a vertex's, a new curve begins (an element between two
  vertex nodes is a curve of one segment);
- those runs of elements belong to the curves in `getEntities` order, skipping curves
  without elements: a run goes to the next curve whose end vertices carry its end
  nodes;
- a curve of k elements has k - 1 inner nodes, the next k - 1 in the bulk node list.

Every assignment is checked (the inner nodes a curve gets are the ones its elements
use, every run and node is used up); where a check fails, the table is read entity by
entity instead (`read_by_entity`), so the result is always the per-entity one.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ...grouping import ranges, unique_rows, unique_values

GMSH_LINE = 1
GMSH_POINT = 15

_DIM_SHIFT = 40
"""An entity's (dim, tag) as one integer: dim << 40 | tag (gmsh's tags are far smaller)."""


class EntitySpans(Mapping):
    """(dim, tag) -> its rows, as the dicts `read_by_entity` makes give them (`nodes`: a
    tuple (first, last + 1, first, last + 1); with `listed`, `elements`: a list of one
    (type, first, last + 1, first, last + 1), or none where `present` is False), held in
    arrays: as dicts of tuples, the 30 x 30 grid's 204,000 vertices and curves took about
    120 MB of the meshing process at its peak (tracemalloc), and kept the pages their
    reference counts sit on for the face groups' children to copy. `rows(keys)` gives
    many at once."""

    def __init__(self, dims: np.ndarray, tags: np.ndarray, values: np.ndarray, present: np.ndarray | None = None,
                 listed: bool = False):
        keys = (np.asarray(dims, dtype=np.int64) << _DIM_SHIFT) | np.asarray(tags, dtype=np.int64)
        self._order = np.argsort(keys, kind="stable")
        self._sorted = keys[self._order]
        self._keys = keys
        self._values = np.asarray(values, dtype=np.int64)
        if self._values.ndim != 2:
            self._values = self._values.reshape(len(keys), -1)
        self._present = np.ones(len(keys), dtype=bool) if present is None else np.asarray(present, dtype=bool)
        self._listed = listed

    def _find(self, keys: np.ndarray) -> np.ndarray:
        """Rows (in build order) of the combined keys; -1 where absent."""
        if not len(self._sorted):
            return np.full(len(keys), -1, dtype=np.int64)
        at = np.minimum(np.searchsorted(self._sorted, keys), len(self._sorted) - 1)
        return np.where(self._sorted[at] == keys, self._order[at], -1)

    @staticmethod
    def _combined(keys) -> np.ndarray:
        pairs = np.asarray(keys, dtype=np.int64).reshape(-1, 2)
        return (pairs[:, 0] << _DIM_SHIFT) | pairs[:, 1]

    def _row(self, key) -> int:
        """The row of one (dim, tag), -1 where absent."""
        dim, tag = key
        return int(self._find(np.array([(int(dim) << _DIM_SHIFT) | int(tag)], dtype=np.int64))[0])

    def __getitem__(self, key):
        row = self._row(key)
        if row < 0:
            raise KeyError(key)
        value = tuple(self._values[row].tolist())
        if self._listed:
            return [value] if self._present[row] else []
        return value

    def __contains__(self, key) -> bool:
        try:
            return self._row(key) >= 0
        except (TypeError, ValueError):  # not a (dim, tag) pair
            return False

    def __iter__(self):
        for key in self._keys.tolist():
            yield (key >> _DIM_SHIFT, key & ((1 << _DIM_SHIFT) - 1))

    def __len__(self) -> int:
        return len(self._keys)

    def holds_all(self, keys) -> bool:
        return bool(np.all(self._find(self._combined(keys)) >= 0)) if len(keys) else True

    def rows(self, keys) -> tuple[np.ndarray, np.ndarray]:
        """The values of many keys at once ((n, width) ints) and whether each has one
        (`present`); KeyError for a key not held."""
        found = self._find(self._combined(keys)) if len(keys) else np.zeros(0, dtype=np.int64)
        if np.any(found < 0):
            raise KeyError(tuple(np.asarray(keys).reshape(-1, 2)[int(np.argmax(found < 0))]))
        return self._values[found], self._present[found]


def spans_of(mapping, keys) -> np.ndarray:
    """`np.array([mapping[k] for k in keys])` of a `nodes` mapping, in arrays where it is
    an `EntitySpans`."""
    if isinstance(mapping, EntitySpans):
        return mapping.rows(keys)[0]
    return np.array([mapping[k] for k in keys], dtype=np.int64).reshape(-1, 4)


@dataclass
class CurveTable:
    """Per vertex and curve, its mesh as gmsh's per-entity calls give it, in flat arrays:
    `nodes[(dim, tag)]` = (first, last + 1) rows of `node_tags` (and of the (n, 3)
    `node_xyz`, and of `node_params`, which curves' nodes have and vertices' not);
    `elements[(dim, tag)]` = [(type, first, last + 1 rows of `element_tags`, first,
    last + 1 of `element_nodes`)] per element type."""

    node_tags: np.ndarray
    node_xyz: np.ndarray
    node_params: np.ndarray
    nodes: Mapping[tuple[int, int], tuple[int, int, int, int]]
    element_tags: np.ndarray
    element_nodes: np.ndarray
    elements: Mapping[tuple[int, int], list[tuple[int, int, int, int, int]]]
    by_entity: bool = False
    """True where the bulk reading's checks failed and it was read entity by entity."""

    def entity_nodes(self, dim: int, tag: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, b, pa, pb = self.nodes[dim, tag]
        return self.node_tags[a:b], self.node_xyz[a:b].ravel(), self.node_params[pa:pb]

    def entity_elements(self, dim: int, tag: int) -> tuple[list[int], list[np.ndarray], list[np.ndarray]]:
        parts = self.elements[dim, tag]
        return ([typ for typ, *_ in parts], [self.element_tags[e0:e1] for _, e0, e1, _, _ in parts],
                [self.element_nodes[n0:n1] for *_, n0, n1 in parts])


def read(curve_ends: dict[int, tuple[int, ...]] | None = None) -> CurveTable:
    """The current model's vertex and curve mesh (`read_bulk`, else `read_by_entity`).
    `curve_ends`: curve tag -> its vertices' tags, where the caller knows them
    (`match.read_topology`'s, which are gmsh's boundaries set for set), so that the
    bulk reading asks gmsh for no curve's boundary (130,000 calls on the 30 x 30 grid)."""
    table = read_bulk(curve_ends)
    return table if table is not None else read_by_entity()


def read_bulk(curve_ends: dict[int, tuple[int, ...]] | None = None) -> CurveTable | None:
    """The table from the bulk calls, or None where a check fails (`read`)."""
    import gmsh

    vertices = [t for _, t in gmsh.model.getEntities(0)]
    curves = [t for _, t in gmsh.model.getEntities(1)]
    v_tags, v_xyz, _ = gmsh.model.mesh.getNodes(0, -1)
    v_types, v_etags, v_enodes = gmsh.model.mesh.getElements(0, -1)
    v_tags = np.asarray(v_tags)
    if vertices and (len(v_tags) != len(vertices) or list(v_types) != [GMSH_POINT]
                     or not np.array_equal(np.asarray(v_enodes[0]), v_tags)):
        return None  # not one node and one point element per vertex
    c_tags, c_xyz, c_params = gmsh.model.mesh.getNodes(1, -1, includeBoundary=False, returnParametricCoord=True)
    c_types, c_etags, c_enodes = gmsh.model.mesh.getElements(1, -1)
    c_tags = np.asarray(c_tags)
    if list(c_types) not in ([GMSH_LINE], []) or len(c_params) != len(c_tags):
        return None
    etags = np.asarray(c_etags[0]) if len(c_types) else np.zeros(0, dtype=np.uint64)
    pairs = np.asarray(c_enodes[0]).reshape(-1, 2) if len(c_types) else np.zeros((0, 2), dtype=np.uint64)
    vertex_node = dict(zip(vertices, v_tags.tolist()))
    at_vertex = np.isin(pairs, v_tags)
    runs = _runs(pairs, at_vertex) + [len(pairs)]
    n_v = len(vertices)
    known = curve_ends or {}
    # per curve, in `curves` order: its first inner node (in the curves' own rows), how many,
    # its first and last + 1 element rows, and whether it has elements
    spans = _each_curve_its_run(curves, known, vertex_node, pairs, at_vertex, runs, c_tags)
    if spans is None:
        spans = _curves_walked(curves, known, vertex_node, pairs, at_vertex, runs, c_tags)
        if spans is None:
            return None
    first, inner, start, stop, meshed = spans
    unmeshed = [c for c, has in zip(curves, meshed.tolist()) if not has]
    for c in unmeshed:  # rare (a degenerate edge): make sure it has no mesh indeed
        if len(gmsh.model.mesh.getElements(1, c)[0]) or len(gmsh.model.mesh.getNodes(1, c)[0]):
            return None
    v_elements = np.asarray(v_etags[0]) if len(v_types) else np.zeros(0, dtype=np.uint64)
    dims = np.concatenate([np.zeros(n_v, dtype=np.int64), np.ones(len(curves), dtype=np.int64)])
    tags = np.array(vertices + curves, dtype=np.int64)
    v_rows = np.arange(n_v, dtype=np.int64)
    zeros = np.zeros(n_v, dtype=np.int64)
    node_spans = np.concatenate([np.column_stack([v_rows, v_rows + 1, zeros, zeros]),
                                 np.column_stack([n_v + first, n_v + first + inner, first, first + inner])])
    element_spans = np.concatenate([
        np.column_stack([np.full(n_v, GMSH_POINT), v_rows, v_rows + 1, v_rows, v_rows + 1]),
        np.column_stack([np.full(len(curves), GMSH_LINE), n_v + start, n_v + stop, n_v + 2 * start, n_v + 2 * stop])])
    return CurveTable(
        node_tags=np.concatenate([v_tags, c_tags]),
        node_xyz=np.concatenate([np.asarray(v_xyz, dtype=float), np.asarray(c_xyz, dtype=float)]).reshape(-1, 3),
        node_params=np.asarray(c_params, dtype=float),
        nodes=EntitySpans(dims, tags, node_spans),
        element_tags=np.concatenate([v_elements, etags]),
        element_nodes=np.concatenate([v_tags, pairs.ravel()]),
        elements=EntitySpans(dims, tags, element_spans, np.concatenate([np.ones(n_v, dtype=bool), meshed]), listed=True),
    )


def _curves_walked(curves: list[int], known: dict, vertex_node: dict, pairs: np.ndarray, at_vertex: np.ndarray,
                   runs: list[int], c_tags: np.ndarray):
    """`_each_curve_its_run`'s arrays by walking the curves one by one, a curve without
    elements taking no run (`read_bulk`'s docstring); None where a check fails."""
    import gmsh

    run, first_inner = 0, 0
    first, inner_of, start_of, stop_of, meshed = [], [], [], [], []
    for c in curves:
        ends = known.get(c)
        if ends is None:
            ends = [abs(v) for _, v in gmsh.model.getBoundary([(1, c)], combined=False, oriented=False)]
        ends = {vertex_node.get(v) for v in ends}
        start, stop = (runs[run], runs[run + 1]) if run + 1 < len(runs) else (0, 0)
        if stop > start and ends == set(pairs[start:stop][at_vertex[start:stop]].tolist()):
            inner = stop - start - 1
            if not np.array_equal(np.sort(c_tags[first_inner:first_inner + inner]),
                                  unique_values(pairs[start:stop][~at_vertex[start:stop]])):
                return None
            first.append(first_inner), inner_of.append(inner), start_of.append(start), stop_of.append(stop)
            meshed.append(True)
            first_inner += inner
            run += 1
        else:  # no elements: no nodes, an empty element span
            first.append(first_inner), inner_of.append(0), start_of.append(0), stop_of.append(0)
            meshed.append(False)
    if run + 1 != len(runs) or first_inner != len(c_tags):
        return None
    return tuple(np.array(a, dtype=np.int64) for a in (first, inner_of, start_of, stop_of)) + \
        (np.array(meshed, dtype=bool),)


def _each_curve_its_run(curves: list[int], known: dict, vertex_node: dict, pairs: np.ndarray, at_vertex: np.ndarray,
                        runs: list[int], c_tags: np.ndarray) -> dict | None:
    """What `read_bulk`'s walk gives where every curve has elements (nearly always): run k
    of elements is curve k's, checked in arrays for all curves at once (its vertex nodes
    are the curve's ends, its inner nodes the next ones in the node list); per curve, its
    first inner node (counted from the curves' own rows), how many, and its first and
    last + 1 element rows. None where that
    is not so (the walk decides then: a curve without elements, a check failing).
    Arrays in `curves` order: first inner node, inner nodes, first and last + 1 element
    rows, and that each has elements."""
    if not curves or len(runs) - 1 != len(curves):
        return None
    ends = [known.get(c) for c in curves]
    if any(e is None for e in ends):
        return None
    end_rows = [(k, vertex_node.get(v)) for k, vs in enumerate(ends) for v in vs]
    if any(node is None for _, node in end_rows):
        return None
    starts, stops = np.array(runs[:-1], dtype=np.int64), np.array(runs[1:], dtype=np.int64)
    lengths = stops - starts
    run_of = np.repeat(np.repeat(np.arange(len(curves), dtype=np.int64), lengths), 2)  # per entry of pairs.ravel()
    flat, on_vertex = pairs.ravel().astype(np.int64), at_vertex.ravel()
    at_ends = unique_rows(np.column_stack([run_of[on_vertex], flat[on_vertex]]))
    if not np.array_equal(at_ends, unique_rows(np.array(end_rows, dtype=np.int64).reshape(-1, 2))):
        return None
    inner = lengths - 1
    if int(inner.sum()) != len(c_tags):
        return None
    owner = np.repeat(np.arange(len(curves), dtype=np.int64), inner)
    tags = c_tags.astype(np.int64)
    order = np.lexsort((tags, owner))
    listed = np.column_stack([owner[order], tags[order]])
    used = unique_rows(np.column_stack([run_of[~on_vertex], flat[~on_vertex]]))
    if not np.array_equal(listed, used.reshape(-1, 2)):
        return None
    first = np.cumsum(inner) - inner
    return first, inner, starts, stops, np.ones(len(curves), dtype=bool)


def _runs(pairs: np.ndarray, at_vertex: np.ndarray) -> list[int]:
    """The rows of `pairs` where a curve's elements begin: where an element shares no
    node that is not a vertex's (`at_vertex`) with the one before."""
    if not len(pairs):
        return []
    prev, this = pairs[:-1], pairs[1:]
    shared = np.zeros(len(this), dtype=bool)
    for i in (0, 1):
        for j in (0, 1):
            shared |= (this[:, i] == prev[:, j]) & ~at_vertex[1:, i]
    return [0] + (np.flatnonzero(~shared) + 1).tolist()


def read_by_entity() -> CurveTable:
    """The same table, entity by entity (where `read_bulk`'s checks failed)."""
    import gmsh

    node_tags, node_xyz, node_params, element_tags, element_nodes = [], [], [], [], []
    nodes, elements = {}, {}
    counts = [0, 0, 0, 0]
    for dim in (0, 1):
        for _, t in gmsh.model.getEntities(dim):
            ntags, xyz, params = gmsh.model.mesh.getNodes(dim, t, includeBoundary=False, returnParametricCoord=dim == 1)
            nodes[dim, t] = (counts[0], counts[0] + len(ntags), counts[1], counts[1] + len(params))
            counts[0] += len(ntags)
            counts[1] += len(params)
            node_tags.append(np.asarray(ntags))
            node_xyz.append(np.asarray(xyz, dtype=float))
            node_params.append(np.asarray(params, dtype=float))
            parts = []
            for typ, et, en in zip(*gmsh.model.mesh.getElements(dim, t)):
                parts.append((int(typ), counts[2], counts[2] + len(et), counts[3], counts[3] + len(en)))
                counts[2] += len(et)
                counts[3] += len(en)
                element_tags.append(np.asarray(et))
                element_nodes.append(np.asarray(en))
            elements[dim, t] = parts

    def flat(parts, dtype):
        return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)

    return CurveTable(flat(node_tags, np.uint64), flat(node_xyz, float).reshape(-1, 3), flat(node_params, float),
                      nodes, flat(element_tags, np.uint64), flat(element_nodes, np.uint64), elements, by_entity=True)


def node_rows(table: CurveTable, keys: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray] | None:
    """The rows of `table.node_tags` of the entities `keys` ((dim, tag), each in the
    table), entity after entity, a curve's in order of their parameter along it (what a
    stable argsort of each curve's parameters gives), and how many each entity has; None
    where a curve's nodes and parameters do not pair up."""
    if not keys:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    spans = spans_of(table.nodes, keys)
    counts = spans[:, 1] - spans[:, 0]
    rows = ranges(spans[:, 0], spans[:, 1])
    curve = np.array([dim == 1 for dim, _ in keys])
    if not curve.any():
        return rows, counts
    if not np.array_equal(counts[curve], spans[curve, 3] - spans[curve, 2]):
        return None
    owner = np.repeat(np.arange(len(keys), dtype=np.int64), counts)
    along = np.zeros(len(rows))
    along[np.repeat(curve, counts)] = table.node_params[ranges(spans[curve, 2], spans[curve, 3])]
    order = np.argsort(along, kind="stable")
    order = order[np.argsort(owner[order], kind="stable")]  # by entity, by parameter within one
    return rows[order], counts
