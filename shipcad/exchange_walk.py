"""One walk over a shape's faces and their edges, for everything the exchange files need
of them: the inner edges and vertices to cut along (`exchange_split`), the sets of faces
connected through shared edges (the file's shells) and the edges the STEP writer shares
within a shell (its manifold patches, `exchange_shells`).

Before, each of those walked every face's edges again through OCCT's explorers and
maps (four walks and an edge-to-faces map); one walk asks OCCT once per edge of a
face (15 x 15 grid: the STEP's preparation 3.3 -> 0.8 s of CPU).
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FaceWalk:
    """The faces of a shape (`faces`, `TopExp::MapShapes` order, 1-based) and, per face
    (position k - 1), its edges as found by `TopExp_Explorer` (ids: 1-based indices in
    `edges`, one per edge whatever its orientation; an edge met twice is listed twice)."""

    faces: object
    """`TopTools_IndexedMapOfShape` of the faces."""
    edges: object
    """`TopTools_IndexedMapOfShape` of the edges, in the order the walk met them."""
    face_edges: list[list[int]] = field(default_factory=list)
    visible: list[list[int]] = field(default_factory=list)
    """Per face: its forward and reversed, non-degenerate edges (what the STEP writer
    writes of the face's loops, and shares between the faces of a shell)."""
    all_visible: bool = True
    """False where some face holds an INTERNAL or EXTERNAL edge (the writer leaves it out)."""
    inner_edges: dict[int, list] = field(default_factory=dict)
    """Face index -> its INTERNAL edges (as the explorer gives them), for faces with any."""
    inner_vertices: dict[int, list] = field(default_factory=dict)
    """Face index -> its vertices lying inside it on their own (`fuse.internal_vertices`)."""

    @property
    def inner_count(self) -> int:
        return sum(len(v) for v in self.inner_edges.values()) + sum(len(v) for v in self.inner_vertices.values())

    def connected_groups(self) -> list[list[int]]:
        """Face indices grouped into sets connected through shared edges (any orientation),
        each in increasing order, the sets by their first face."""
        parent = list(range(len(self.face_edges) + 1))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        first_face: dict[int, int] = {}
        for k, edges in enumerate(self.face_edges, start=1):
            for e in edges:
                other = first_face.setdefault(e, k)
                if other != k:
                    a, b = root(other), root(k)
                    if a != b:
                        parent[max(a, b)] = min(a, b)
        groups: dict[int, list[int]] = {}
        for k in range(1, len(self.face_edges) + 1):
            groups.setdefault(root(k), []).append(k)
        return [groups[r] for r in sorted(groups)]


def walk_faces(shape) -> FaceWalk:
    """`FaceWalk` of `shape`: one explorer pass over each face's edges, and a vertex
    explorer that stops at once on the faces with no vertex of their own (nearly all)."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_FORWARD, TopAbs_INTERNAL, TopAbs_REVERSED, TopAbs_VERTEX
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    from .repair.fuse import internal_vertices, shape_map

    faces = shape_map(shape, TopAbs_FACE)
    edges = TopTools_IndexedMapOfShape()
    walk = FaceWalk(faces, edges)
    degenerate: set[int] = set()
    written = (TopAbs_FORWARD, TopAbs_REVERSED)
    explorer = TopExp_Explorer()
    for k in range(1, faces.Extent() + 1):
        face = faces.FindKey(k)
        ids, visible, inner = [], [], []
        explorer.Init(face, TopAbs_EDGE)
        while explorer.More():
            e = explorer.Current()
            known = edges.Extent()
            i = edges.Add(e)
            if i > known and BRep_Tool.Degenerated_s(TopoDS.Edge_s(e)):
                degenerate.add(i)
            ids.append(i)
            orientation = e.Orientation()
            if orientation in written:
                if i not in degenerate:
                    visible.append(i)
            else:
                walk.all_visible = False
                if orientation == TopAbs_INTERNAL:
                    inner.append(e)
            explorer.Next()
        walk.face_edges.append(ids)
        walk.visible.append(visible)
        if inner:
            walk.inner_edges[k] = inner
        explorer.Init(face, TopAbs_VERTEX, TopAbs_EDGE)
        if explorer.More():  # a vertex outside the face's edges: inside the face, unless an edge ends there too
            found = internal_vertices(face)
            if found:
                walk.inner_vertices[k] = found
    return walk
