"""A face group's own gmsh model, made in its child (`load_group_model`).

The child is forked from the process that holds the whole model with the curves'
mesh. Instead of removing every entity its faces do not need (gmsh's removal costs
what is removed times what is left: quadratic in the model, 6-15 s per child on the
30 x 30 grid), it reads a BREP of its faces alone (`mesher.sub_brep`) into a new
gmsh model. The faces' mesh is the one the whole model cut down would give, byte for
byte, because everything gmsh's meshing depends on is made the same:

- the entities get the whole model's tags (the vertices matched by position, the
  curves and faces taken in the sub-BREP's order once their boundaries are found to be
  the whole model's: `_retag`), so they are in the same order;
- gmsh numbers curves in the order it first meets them below the faces, and a
  vertex lists its curves in that order; the sub-BREP's first face carries every
  curve in the whole model's order (removed once read), so the lists are the same;
- the plan's per-entity settings are set and the curves meshed as they were in the
  whole model (`group_settings`): gmsh keeps what it learnt of a curve while meshing
  it, and Packing of Parallelograms meshes the curves again from it;
- that mesh, the same nodes as the whole model's, is given the whole model's node and
  element numbers (`renumber_like`; where it is not the same, the whole model's is
  copied in instead), and new ones are numbered after the whole model's largest
  (`_number_from`): gmsh orders some of its working sets by node number.

Only models of more than `OWN_MODEL_FACES` faces are meshed so; on smaller ones cutting
the whole model down is cheaper.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ...manifest import Manifest
from ...sub_brep import BrepSource, read_source, sub_brep
from ..base import BrepError, MeshingError
from .apply import apply_plan
from .curve_table import CurveTable, EntitySpans
from .curve_table import node_rows, ranges
from .curve_table import read as read_curve_table
from .generate import generate_1d, remesh_curves
from .match import GmshEntities, curve_midpoints, downward, match_points, match_tolerance, point_positions
from .session import import_brep
from .settings import GmshSettings


@dataclass
class GroupModels:
    """What a child needs to make its group's model: the BREP parsed, the manifest, the
    whole model's entities, the tolerance they were matched with, and `configure()`,
    which sets the plan's per-entity settings on the current model (whole-model tags;
    entities the model does not hold are left out)."""

    source: BrepSource
    manifest: Manifest
    ents: GmshEntities
    tolerance: float
    configure: Callable[[], None]
    whole: "WholeModel | None" = None
    """What the children need of the whole model, once it is dropped (`drop_whole_model`)."""


OWN_MODEL_FACES = 2000
"""Models of more faces than this mesh each face group in a model of its own; smaller
ones cut the whole model down in each child, which is cheaper there and gives the
same mesh. Measured: a child of G1 (948 faces, groups of 48) cuts in 0.025 s and
makes its own model in 0.06 s; the cut grows with the model times the group (30 x 30
grid, 54,723 faces in groups of 856: 6-90 s, median 12.5 s), the own model with the
group (0.7-6.7 s, median 2.2 s, on a loaded machine)."""


def group_models(brep_path, manifest: Manifest, ents, configure, messages: list[str],
                 source: BrepSource | None = None) -> GroupModels | None:
    """What the face groups' children make their own models from, or None: on models of
    at most `OWN_MODEL_FACES` faces, and where the BREP cannot be cut without
    OpenCASCADE (said in `messages`); the children cut the whole model down then.
    `source`: the BREP parsed already (`sub_brep.source_of`)."""
    if len(manifest.faces) <= OWN_MODEL_FACES:
        return None
    try:
        source = source if source is not None else read_source(brep_path)
    except BrepError as exc:
        messages.append(f"face groups meshed in the whole model cut down: {exc}")
        return None
    return GroupModels(source, manifest, ents, match_tolerance(manifest), configure)


def group_settings(plan, ents, settings: GmshSettings, opts: dict, bumped: dict[int, int]) -> None:
    """The plan's per-entity settings on a face group's model, and its curves meshed,
    as this process did on the whole model: `apply_plan`, the curves' mesh, the divisions
    given for even faces and the curves' mesh again. The mesh is then replaced by this
    process's (`add_curve_mesh`), but gmsh keeps what it learnt of each curve while
    meshing it (its length, ...), and the faces' mesh depends on that."""
    import gmsh

    apply_plan(plan, ents, settings)
    generate_1d(opts, settings, plan.size)
    held = {t for _, t in gmsh.model.getEntities(1)}
    present = {edge: n for edge, n in bumped.items() if ents.edge_tag[edge] in held}
    if present:
        remesh_curves(present, ents, settings, dict(opts, **{"Mesh.MeshSizeMax": opts.get("Mesh.MeshSizeMax", plan.size)}))


def needed_entities(faces: list[int]) -> tuple[set[int], set[int]]:
    """The curves and vertices (gmsh tags) the faces need, from the current model: their
    boundary and embedded curves, those curves' vertices, the embedded vertices."""
    import gmsh

    curves: set[int] = set()
    vertices: set[int] = set()
    for t in faces:
        for _, c in gmsh.model.getBoundary([(2, t)], oriented=False):
            curves.add(abs(c))
        for d, e in gmsh.model.mesh.getEmbedded(2, t):
            (curves if d == 1 else vertices).add(e)
    for c in curves:
        for _, v in gmsh.model.getBoundary([(1, c)], oriented=False):
            vertices.add(abs(v))
    return curves, vertices


@dataclass
class CurveMesh:
    """The mesh of some vertices and curves: per entity (dim, tag) its nodes (tags,
    coordinates, parameters on a curve) and its elements (types, tags, node tags)."""

    nodes: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]
    elements: dict[tuple[int, int], tuple[list[int], list[np.ndarray], list[np.ndarray]]]


@dataclass
class WholeModel:
    """What the groups' children need of the whole model once it is dropped
    (`drop_whole_model`): its curve mesh, what `needed_entities` reads of its
    boundaries, and its largest node and element numbers."""

    curves: CurveTable
    curve_ends: dict[int, tuple[int, ...]]
    """Curve tag -> its vertices, as `needed_entities` takes them."""
    face_needs: dict[int, tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]]
    """Face tag -> its boundary curves, embedded curves and embedded vertices."""
    numbers: tuple[int, int]

    def needed(self, faces: list[int]) -> tuple[set[int], set[int]]:
        """`needed_entities` of the whole model."""
        curves: set[int] = set()
        vertices: set[int] = set()
        for t in faces:
            bounding, inside, points = self.face_needs[t]
            curves.update(bounding)
            curves.update(inside)
            vertices.update(points)
        for c in curves:
            vertices.update(self.curve_ends[c])
        return curves, vertices

    def curve_mesh(self, curves: set[int], vertices: set[int]) -> CurveMesh:
        """The whole model's mesh on these vertices and curves (per entity, as gmsh gives it)."""
        nodes, elements = {}, {}
        for dim, tags in ((0, vertices), (1, curves)):
            for t in sorted(tags):
                nodes[dim, t] = tuple(a.copy() for a in self.curves.entity_nodes(dim, t))
                types, etags, enodes = self.curves.entity_elements(dim, t)
                elements[dim, t] = (types, [a.copy() for a in etags], [a.copy() for a in enodes])
        return CurveMesh(nodes, elements)


def curve_ends_of(ents, topology) -> dict[int, tuple[int, ...]]:
    """Curve tag -> its vertices' tags, from `topology` (`match.read_topology`: gmsh's
    adjacencies, in manifest indices)."""
    return {ents.edge_tag[e]: tuple(ents.vertex_tag[v] for v in ends) for e, ends in topology.edge_vertices.items()}


def drop_whole_model(models: GroupModels, curves: CurveTable, topology, embedded: tuple[dict, dict],
                     curve_ends: dict[int, tuple[int, ...]] | None = None) -> None:
    """Keep what the groups' children need of the whole model (`WholeModel`, with
    `curves`, its curve mesh) and drop the model from gmsh, leaving an empty one of the
    same name current: on the 30 x 30 grid it held 0.8 GB of the meshing process while
    the children meshed and the mesh was put together. The curves' vertices and the
    faces' boundary curves come from `topology` (`match.read_topology`, gmsh's
    adjacencies in manifest indices) and the faces' embedded curves and vertices from
    `embedded` (the plan's `embedded_edges`, `embedded_vertices`), which is what gmsh's
    boundaries and embedded entities give, set for set (checked on G1, G2, W1, deck_panel
    and the 15 x 15 grid), without 130,000 calls to gmsh on the 30 x 30 grid (~4 s)."""
    import gmsh

    from ...resources import return_free_memory

    ents = models.ents
    edges_inside, points_inside = embedded
    curve_ends = curve_ends if curve_ends is not None else curve_ends_of(ents, topology)
    face_needs = {ents.face_tag[f]: (tuple(ents.edge_tag[e] for e in bounding),
                                     tuple(ents.edge_tag[e] for e in edges_inside.get(f, ())),
                                     tuple(ents.vertex_tag[v] for v in points_inside.get(f, ())))
                  for f, bounding in topology.face_edges.items()}
    models.whole = WholeModel(curves, curve_ends, face_needs,
                              (int(gmsh.model.mesh.getMaxNodeTag()), int(gmsh.model.mesh.getMaxElementTag())))
    name = gmsh.model.getCurrent()
    gmsh.model.remove()
    gmsh.model.add(name)
    return_free_memory()


def add_curve_mesh(mesh: CurveMesh) -> None:
    """`mesh` put on the current model's entities of the same tags (nodes first: the
    curves' elements use the vertices' nodes)."""
    import gmsh

    for (dim, t), (ntags, xyz, params) in mesh.nodes.items():
        if len(ntags):
            gmsh.model.mesh.addNodes(dim, t, ntags, xyz, params if dim == 1 else [])
    for (dim, t), (types, etags, enodes) in mesh.elements.items():
        for typ, et, en in zip(types, etags, enodes):
            gmsh.model.mesh.addElementsByType(t, typ, et, en)


def load_group_model(models: GroupModels, faces: list[int]) -> tuple[set[int], set[int]]:
    """Make the faces' own model the current one (`faces`: whole-model tags), with the
    whole model's tags, the plan's settings and the curves' mesh; returns the curves
    and vertices it holds."""
    import gmsh

    if models.whole is None:
        raise MeshingError("a face group's own model needs the whole model's curve table (drop_whole_model)")
    curves, vertices = models.whole.needed(faces)
    numbers = models.whole.numbers
    ents = models.ents
    wanted = {2: sorted(faces), 1: sorted(curves), 0: sorted(vertices)}
    text = sub_brep(models.source, [ents.tag_face[t] for t in wanted[2]], [ents.tag_edge[t] for t in wanted[1]],
                    [ents.tag_vertex[t] for t in wanted[0]], edge_carrier=bool(wanted[1]))
    gmsh.model.add(gmsh.model.getCurrent())  # the same name: gmsh names some of its files after it
    handle, path = tempfile.mkstemp(prefix="shipcad-group-", suffix=".brep")
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(text)
        import_brep(path)
    finally:
        os.unlink(path)
    if wanted[1]:
        gmsh.model.removeEntities([(2, 1)])  # the edges' carrier, the first face read
    _retag(models, wanted)
    models.configure()
    if not renumber_like(models.whole.curves, read_curve_table(models.whole.curve_ends), wanted[0], wanted[1]):
        gmsh.model.mesh.clear()
        add_curve_mesh(models.whole.curve_mesh(curves, vertices))
    _number_from(*numbers)
    return curves, vertices


def renumber_like(whole: CurveTable, table: CurveTable, vertices: list[int], curves: list[int]) -> bool:
    """Give the current model's nodes and elements on `vertices` and `curves` (tags,
    sorted) the whole model's numbers (`whole`: its curve mesh), where they are the same
    nodes (the same number along each curve, at the same places) and the same elements;
    False (and nothing changed) where not. `table`: the current model's curve mesh
    (`curve_table.read`: a few bulk calls rather than two per entity, 0.15 s of a 15 x 15
    grid's group set-up of 0.43 s), compared with the whole model's in arrays, not entity
    by entity. One renumbering instead of adding the nodes and elements entity by entity:
    gmsh rebuilds its node index after every entity's elements added (minutes on the
    30 x 30 grid's groups)."""
    import gmsh

    keys = [(0, v) for v in vertices] + [(1, c) for c in curves]
    if not _holds_all(table.nodes, keys):
        return False
    mine, theirs = node_rows(table, keys), node_rows(whole, keys)
    if mine is None or theirs is None or not np.array_equal(mine[1], theirs[1]):
        return False
    if not np.array_equal(table.node_xyz[mine[0]], whole.node_xyz[theirs[0]]):
        return False
    old_nodes, new_nodes = table.node_tags[mine[0]], whole.node_tags[theirs[0]]
    rename = _renaming([old_nodes], [new_nodes]) if keys else _renaming([], [])
    elements = _same_elements(whole, table, keys, rename)
    if elements is None:
        return False
    if keys:
        gmsh.model.mesh.renumberNodes(old_nodes.tolist(), new_nodes.tolist())
    if len(elements[0]):
        gmsh.model.mesh.renumberElements(elements[0], elements[1])
    return True


def _same_elements(whole: CurveTable, table: CurveTable, keys, rename) -> tuple[list[int], list[int]] | None:
    """The current model's element numbers on the entities `keys` and the whole model's
    for the same elements (their nodes renamed by `rename`), or None where they are not
    the same elements. In arrays where every entity has one element type in both and the
    rows are in the same order (nearly always), else entity by entity."""
    single = _single_parts(table.elements, keys), _single_parts(whole.elements, keys)
    if single[0] is not None and single[1] is not None and np.array_equal(single[0][:, 0], single[1][:, 0]):
        a, b = single[0][:, 1:], single[1][:, 1:]
        if np.array_equal(a[:, 1] - a[:, 0], b[:, 1] - b[:, 0]) and np.array_equal(a[:, 3] - a[:, 2], b[:, 3] - b[:, 2]):
            mine_nodes = rename(table.element_nodes[ranges(a[:, 2], a[:, 3])].astype(np.int64))
            if np.array_equal(mine_nodes, whole.element_nodes[ranges(b[:, 2], b[:, 3])].astype(np.int64)):
                return (table.element_tags[ranges(a[:, 0], a[:, 1])].astype(np.int64).tolist(),
                        whole.element_tags[ranges(b[:, 0], b[:, 1])].astype(np.int64).tolist())
    old_elements, new_elements = [], []
    for key in keys:
        types, etags, enodes = whole.entity_elements(*key)
        my_types, my_tags, my_nodes = table.entity_elements(*key)
        if sorted(my_types) != sorted(types):
            return None
        for typ, et, en in zip(types, etags, enodes):
            k = list(my_types).index(typ)
            width = len(en) // max(1, len(et))
            mine = rename(np.asarray(my_nodes[k], dtype=np.int64)).reshape(-1, width)
            if np.array_equal(mine, np.asarray(en, dtype=np.int64).reshape(-1, width)):  # the same rows in the same order
                old_elements.extend(np.asarray(my_tags[k], dtype=np.int64).tolist())
                new_elements.extend(np.asarray(et, dtype=np.int64).tolist())
                continue
            theirs = {tuple(row): int(e) for row, e in zip(np.asarray(en).reshape(-1, width).tolist(), et)}
            rows = [tuple(row) for row in mine.tolist()]
            if len(rows) != len(theirs) or any(row not in theirs for row in rows):
                return None
            old_elements.extend(int(e) for e in my_tags[k])
            new_elements.extend(theirs[row] for row in rows)
    return old_elements, new_elements


def _holds_all(nodes, keys) -> bool:
    """Whether a curve table's `nodes` hold every key."""
    if isinstance(nodes, EntitySpans):
        return nodes.holds_all(keys)
    return all(k in nodes for k in keys)


def _single_parts(elements, keys) -> np.ndarray | None:
    """(n, 5) rows (type, element rows, node rows) of the entities `keys` where each has
    elements of one type only (nearly always), else None."""
    if isinstance(elements, EntitySpans):
        values, present = elements.rows(keys)
        return values if bool(np.all(present)) else None
    parts = [elements[k] for k in keys]
    if not all(len(p) == 1 for p in parts):
        return None
    return np.array([p[0] for p in parts], dtype=np.int64).reshape(-1, 5)


def _renaming(old: list[np.ndarray], new: list[np.ndarray]):
    """A function mapping node numbers in `old` to those at the same places in `new`
    (arrays in, arrays out; -1 for a number not in `old`), in numpy rather than row by row."""
    if not old:
        return lambda tags: np.full(len(tags), -1, dtype=np.int64)
    olds, news = np.concatenate(old).astype(np.int64), np.concatenate(new).astype(np.int64)
    order = np.argsort(olds, kind="stable")
    olds, news = olds[order], news[order]

    def rename(tags: np.ndarray) -> np.ndarray:
        at = np.minimum(np.searchsorted(olds, tags), len(olds) - 1)
        return np.where(olds[at] == tags, news[at], -1)

    return rename


def _number_from(node: int, element: int) -> None:
    """New nodes and elements of the current model numbered after `node` and `element`:
    a node and a point element of those numbers put on a vertex of its own and removed
    again (gmsh keeps the largest number it has given)."""
    import gmsh

    if node <= 0 or element <= 0:
        return
    vertex = gmsh.model.addDiscreteEntity(0)
    gmsh.model.mesh.addNodes(0, vertex, [node], [0.0, 0.0, 0.0])
    gmsh.model.mesh.addElementsByType(vertex, 15, [element], [node])  # 15: a point
    gmsh.model.mesh.clear([(0, vertex)])
    gmsh.model.removeEntities([(0, vertex)])


def _retag(models: GroupModels, wanted: dict[int, list[int]]) -> None:
    """Give the current model's entities the whole model's tags `wanted` (per dimension,
    in the order they were put in the sub-BREP). The vertices are matched by position
    (gmsh numbers them in an order of its own). The curves and faces are numbered by gmsh
    in the sub-BREP's order (`sub_brep`'s edge carrier): that order is taken where every
    one of them is bounded as in the whole model (`_in_order`: each curve by its vertices,
    each face by its curves, one adjacency query each); else they are matched by position
    too (`_by_position`: a face's centre of mass, two thirds of the set-up of its tags on
    the 30 x 30 grid's groups)."""
    import gmsh

    whole = models.whole
    mine = {dim: [t for _, t in gmsh.model.getEntities(dim)] for dim in (0, 1, 2)}
    targets = {0: _by_position(models, 0, mine[0], wanted[0])}
    ends = whole.curve_ends if whole is not None else None
    targets[1] = None if ends is None else _in_order(
        mine[1], wanted[1], downward(1, mine[1]), targets[0], lambda c: ends[c], same_order=True)
    if targets[1] is None:
        targets[1] = _by_position(models, 1, mine[1], wanted[1])
    needs = whole.face_needs if whole is not None else None
    targets[2] = None if needs is None else _in_order(
        mine[2], wanted[2], downward(2, mine[2]), targets[1], lambda f: needs[f][0], same_order=False)
    if targets[2] is None:
        targets[2] = _by_position(models, 2, mine[2], wanted[2])
    for dim in (2, 1, 0):
        _set_tags(dim, targets[dim])


def _in_order(mine: list[int], wanted: list[int], bounded_by: list[list[int]], lower: dict[int, int],
              whole_bounds, same_order: bool) -> dict[int, int] | None:
    """`mine[k]` -> `wanted[k]`, where every entity's boundary (`bounded_by`, this model's
    tags, through `lower`: this model's tags of the dimension below -> the whole model's)
    is `whole_bounds(wanted[k])` (in the same order, or as a set: `same_order`); else None."""
    if len(mine) != len(wanted):
        return None
    for want, down in zip(wanted, bounded_by):
        got = tuple(lower.get(t, 0) for t in down)
        expected = tuple(whole_bounds(want))
        if got != expected and (same_order or sorted(got) != sorted(expected)):
            return None
    return dict(zip(mine, wanted))


def _by_position(models: GroupModels, dim: int, mine: list[int], wanted: list[int]) -> dict[int, int]:
    """This model's tag -> the whole model's, each entity matched by position (a face by
    its centre of mass, a curve by its midpoint, a vertex where it is) to the manifest's."""
    import gmsh

    manifest, ents = models.manifest, models.ents
    kind = {2: "face", 1: "edge", 0: "vertex"}[dim]
    if dim == 2:
        got = [gmsh.model.occ.getCenterOfMass(2, t) for t in mine]
        want = [manifest.faces[ents.tag_face[t] - 1].centroid for t in wanted]
    elif dim == 1:
        got = curve_midpoints(mine)
        want = [manifest.edges[ents.tag_edge[t] - 1].midpoint for t in wanted]
    else:
        got = point_positions(mine)
        want = [manifest.vertices[ents.tag_vertex[t] - 1].xyz for t in wanted]
    mapping, _ = match_points(kind, mine, np.array(got, dtype=float).reshape(-1, 3),
                              np.array(want, dtype=float).reshape(-1, 3), models.tolerance)
    target = {t: wanted[k - 1] for t, k in mapping.items()}
    if sorted(target.values()) != wanted:
        raise MeshingError(f"the group's BREP does not hold the {kind}s it was cut for")
    return target


def _set_tags(dim: int, target: dict[int, int]) -> None:
    """Every entity of `dim` (all of them keys of `target`, which maps them one to one)
    given its tag `target[tag]`: each moved straight to its new tag once that is free,
    and one entity of each cycle first out of the way (a new tag may be another one's
    old tag): about one `setTag` per entity that moves, where moving all aside first
    took two."""
    import gmsh

    moving = {t: w for t, w in target.items() if t != w}
    if not moving:
        return
    at = {t: t for t in moving}  # entity (its first tag) -> its tag now
    waiting = {w: t for t, w in moving.items() if w in target}  # a tag held now -> who waits for it
    ready = sorted((t for t, w in moving.items() if w not in target), reverse=True)
    aside = 1 + max(max(target), max(target.values()))
    first_of_cycle = iter(sorted(moving))  # where only cycles are left, the lowest still to move goes aside

    def freed(tag: int) -> None:
        if tag in waiting:
            ready.append(waiting.pop(tag))

    while moving:
        if not ready:  # only cycles are left: one of them aside
            entity = next(e for e in first_of_cycle if e in moving)
            old = at[entity]
            gmsh.model.setTag(dim, old, aside)
            at[entity] = aside
            aside += 1
            freed(old)
            continue
        entity = ready.pop()
        old = at.pop(entity)
        gmsh.model.setTag(dim, old, moving.pop(entity))
        freed(old)
