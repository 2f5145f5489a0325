"""The repaired model's faces grouped into shells: connected sets (for STEP) or
manifold, consistently oriented patches (for `geometry-shells.brep`)."""
from __future__ import annotations


def connected_shells(shape, walk=None):
    """The faces of `shape` as one open shell per set of faces connected through shared
    edges (a file's shell then holds every edge its faces share), beside the shape's
    loose edges and vertices; faces in `TopExp::MapShapes` order within each shell,
    shells by their first face. `walk`: the shape's `exchange_walk.FaceWalk`, if made."""
    from .exchange_walk import walk_faces

    walk = walk or walk_faces(shape)
    return shells_of_groups(shape, walk, walk.connected_groups())


def shells_of_groups(shape, walk, groups: list[list[int]]):
    """`shape`'s faces in one shell per group of face indices (`FaceWalk.connected_groups`),
    beside the shape's loose edges and vertices."""
    return _shells_beside_the_rest(shape, [[walk.faces.FindKey(k) for k in group] for group in groups])


def _shells_beside_the_rest(shape, shells: list[list]):
    """A compound of one shell per list of faces in `shells`, and the loose (non-face)
    children of `shape` beside them."""
    from OCP.BRep import BRep_Builder
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopoDS import TopoDS_Compound, TopoDS_Iterator, TopoDS_Shell

    builder = BRep_Builder()
    out = TopoDS_Compound()
    builder.MakeCompound(out)
    for faces in shells:
        shell = TopoDS_Shell()
        builder.MakeShell(shell)
        for face in faces:
            builder.Add(shell, face)
        builder.Add(out, shell)
    children = TopoDS_Iterator(shape)
    while children.More():
        if children.Value().ShapeType() != TopAbs_FACE:
            builder.Add(out, children.Value())
        children.Next()
    return out


def manifold_shells(shape):
    """The faces of `shape` in shells, one per manifold patch: faces joined across every
    edge that exactly two faces of the model share (an edge three or more plates meet
    at, a junction, bounds the patches), each face turned so that its neighbours in the
    patch run their shared edges the other way (an orientable patch: a proper open
    shell). Loose edges and vertices (rods, points) stay beside the shells. The faces
    are the same faces (the same TShapes, INTERNAL sub-shapes kept); only their
    grouping and orientation change. Returns (shape, number of shells, faces left in
    their own shell because they could not be turned to agree with a neighbour)."""
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_FORWARD, TopAbs_REVERSED

    from .repair.fuse import ancestors, shape_map, sub_shapes, to_list

    faces = shape_map(shape, TopAbs_FACE)
    edge_faces = ancestors(shape, TopAbs_EDGE, TopAbs_FACE)
    edges = shape_map(shape, TopAbs_EDGE)

    def sense(face, edge_index):
        """How `face` (as oriented) runs edge `edge_index`: +1, -1, or 0 (inside it / twice)."""
        found = [e for e in sub_shapes(face, TopAbs_EDGE) if edges.FindIndex(e) == edge_index]
        if len(found) != 1 or found[0].Orientation() not in (TopAbs_FORWARD, TopAbs_REVERSED):
            return 0
        return -1 if found[0].Orientation() == TopAbs_REVERSED else 1

    neighbours: dict[int, list[tuple[int, int]]] = {k: [] for k in range(1, faces.Extent() + 1)}
    for i in range(1, edge_faces.Extent() + 1):
        around = sorted({faces.FindIndex(f) for f in to_list(edge_faces.FindFromIndex(i))})
        if len(around) == 2:
            e = edges.FindIndex(edge_faces.FindKey(i))
            neighbours[around[0]].append((around[1], e))
            neighbours[around[1]].append((around[0], e))
    turned: dict[int, object] = {}
    patches: list[list[int]] = []
    conflicts = 0
    for seed in range(1, faces.Extent() + 1):
        if seed in turned:
            continue
        turned[seed] = faces.FindKey(seed)
        patch, queue = [seed], [seed]
        while queue:
            k = queue.pop(0)
            for other, e in sorted(neighbours[k]):
                a = sense(turned[k], e)
                if other in turned:
                    if other in patch and a and a == sense(turned[other], e):
                        conflicts += 1
                    continue
                face = faces.FindKey(other)
                b = sense(face, e)
                if a == 0 or b == 0:
                    continue
                turned[other] = face.Reversed() if a == b else face
                patch.append(other)
                queue.append(other)
        patches.append(sorted(patch))
    out = _shells_beside_the_rest(shape, [[turned[k] for k in patch] for patch in patches])
    return out, len(patches), conflicts


def shell_patches(walk, groups: list[list[int]]) -> list[list[list[int]]] | None:
    """For each shell of `shells_of_groups(shape, walk, groups)`, in order: its manifold
    patches (`cad_export.manifold_patches`) as face positions in the shell, found from the
    BREP's edges as the STEP writer shares them within a shell (its faces' forward and
    reversed, non-degenerate edges). None where a face holds an INTERNAL or EXTERNAL
    edge, which the writer leaves out of the file."""
    from .cad_export import manifold_patches

    if not walk.all_visible:
        return None
    return [manifold_patches([walk.visible[k - 1] for k in group]) for group in groups]
