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

from dataclasses import dataclass

import numpy as np

from ...grouping import ranges, unique_rows, unique_values

GMSH_LINE = 1
GMSH_POINT = 15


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
    nodes: dict[tuple[int, int], tuple[int, int, int, int]]
    element_tags: np.ndarray
    element_nodes: np.ndarray
    elements: dict[tuple[int, int], list[tuple[int, int, int, int, int]]]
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
    nodes: dict = {(0, v): (i, i + 1, 0, 0) for i, v in enumerate(vertices)}
    elements: dict = {(0, v): [(GMSH_POINT, i, i + 1, i, i + 1)] for i, v in enumerate(vertices)}
    run, first_inner, unmeshed = 0, 0, []
    known = curve_ends or {}
    in_order = _each_curve_its_run(curves, known, vertex_node, pairs, at_vertex, runs, c_tags)
    for c, (first, inner, start, stop) in (in_order or {}).items():
        nodes[1, c] = (n_v + first, n_v + first + inner, first, first + inner)
        elements[1, c] = [(GMSH_LINE, n_v + start, n_v + stop, n_v + 2 * start, n_v + 2 * stop)]
    if in_order is not None:
        run, first_inner = len(curves), len(c_tags)
    for c in curves if in_order is None else ():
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
            nodes[1, c] = (n_v + first_inner, n_v + first_inner + inner, first_inner, first_inner + inner)
            elements[1, c] = [(GMSH_LINE, n_v + start, n_v + stop, n_v + 2 * start, n_v + 2 * stop)]
            first_inner += inner
            run += 1
        else:
            unmeshed.append(c)
            nodes[1, c] = (n_v + first_inner, n_v + first_inner, first_inner, first_inner)
            elements[1, c] = []
    if run + 1 != len(runs) or first_inner != len(c_tags):
        return None
    for c in unmeshed:  # rare (a degenerate edge): make sure it has no mesh indeed
        if len(gmsh.model.mesh.getElements(1, c)[0]) or len(gmsh.model.mesh.getNodes(1, c)[0]):
            return None
    v_elements = np.asarray(v_etags[0]) if len(v_types) else np.zeros(0, dtype=np.uint64)
    return CurveTable(
        node_tags=np.concatenate([v_tags, c_tags]),
        node_xyz=np.concatenate([np.asarray(v_xyz, dtype=float), np.asarray(c_xyz, dtype=float)]).reshape(-1, 3),
        node_params=np.asarray(c_params, dtype=float),
        nodes=nodes,
        element_tags=np.concatenate([v_elements, etags]),
        element_nodes=np.concatenate([v_tags, pairs.ravel()]),
        elements=elements,
    )


def _each_curve_its_run(curves: list[int], known: dict, vertex_node: dict, pairs: np.ndarray, at_vertex: np.ndarray,
                        runs: list[int], c_tags: np.ndarray) -> dict | None:
    """What `read_bulk`'s walk gives where every curve has elements (nearly always): run k
    of elements is curve k's, checked in arrays for all curves at once (its vertex nodes
    are the curve's ends, its inner nodes the next ones in the node list); per curve, its
    first inner node (counted from the curves' own rows), how many, and its first and
    last + 1 element rows. None where that
    is not so (the walk decides then: a curve without elements, a check failing)."""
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
    first = (np.cumsum(inner) - inner).tolist()
    return {c: spans for c, *spans in zip(curves, first, inner.tolist(), starts.tolist(), stops.tolist())}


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
    spans = np.array([table.nodes[k] for k in keys], dtype=np.int64).reshape(-1, 4)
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
