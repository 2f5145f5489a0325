"""Edges of the repaired BREP shorter than the modelling tolerance.

The repair closes slips up to the tolerance, so an edge shorter than it is rarely a
real feature: it is where two pieces met almost but not quite (a slanted plate against
a flange strip), and the mesher has to put a sliver element on it. They are reported
(in the repair report and as warnings, with place and plates) so that they can be
found, until the repair removes them.
"""
from __future__ import annotations

import math

import numpy as np

from mesher.manifest import Manifest

SHOWN = 10
"""Warnings name this many, shortest first; the report lists them all."""


def short_edges(manifest: Manifest, tolerance: float) -> list[dict]:
    """Every edge shorter than `tolerance`, shortest first (ties by index)."""
    found = [e for e in manifest.edges if e.length < tolerance]
    found.sort(key=lambda e: (e.length, e.index))
    return [{"edge": e.index, "length_mm": round(e.length, 6), "midpoint": [round(c, 3) for c in e.midpoint],
             "sources": [f"{s.kind} {s.id}" for s in e.sources], "roles": list(e.roles)} for e in found]


def short_edge_warnings(edges: list[dict], tolerance: float, label=lambda entity: entity) -> list[str]:
    out = []
    for e in edges[:SHOWN]:
        where = ", ".join(f"{v:.0f}" for v in e["midpoint"])
        of = ", ".join(label(s) for s in e["sources"]) or "no source"
        out.append(f"edge {e['edge']} ({of}): {e['length_mm']:.3g} mm long, below the {tolerance:g} mm tolerance, "
                   f"at ({where}): an element there will be a sliver")
    if len(edges) > SHOWN:
        out.append(f"... {len(edges) - SHOWN} more edges below the tolerance (repair-report.json short_edges)")
    return out


class FaceEdges:
    """The shape's faces, edges and vertices numbered as the manifest numbers them
    (`TopExp::MapShapes`), and per face (position k - 1) the indices of its edges as the
    explorer meets them, and which of those are INTERNAL or EXTERNAL (`off_boundary`:
    face index -> positions in its list; few faces have any), the INTERNAL ones' indices
    (`internal`, as the explorer meets them). One walk that `extremes`, `sharp_corners`
    and the manifest's embedded edges (`describe.face_entries`) share."""

    def __init__(self, shape, maps=None):
        """`maps`: the shape's faces, edges and vertices mapped already (`describe.Numbering`)."""
        from OCP.TopAbs import TopAbs_EDGE, TopAbs_EXTERNAL, TopAbs_FACE, TopAbs_INTERNAL, TopAbs_VERTEX
        from OCP.TopExp import TopExp_Explorer

        from .fuse import shape_map

        self.faces, self.edges, self.vertices = maps or (shape_map(shape, TopAbs_FACE), shape_map(shape, TopAbs_EDGE),
                                                         shape_map(shape, TopAbs_VERTEX))
        self.of_face: list[list[int]] = []
        self.off_boundary: dict[int, set[int]] = {}
        self.internal: dict[int, list[int]] = {}
        """Face index -> the indices of its INTERNAL edges (embedded in it), as met."""
        inside = (TopAbs_INTERNAL, TopAbs_EXTERNAL)
        explorer = TopExp_Explorer()
        for k in range(1, self.faces.Extent() + 1):
            found = []
            explorer.Init(self.faces.FindKey(k), TopAbs_EDGE)
            while explorer.More():
                e = explorer.Current()
                orientation = e.Orientation()
                i = self.edges.FindIndex(e)
                if orientation in inside:
                    self.off_boundary.setdefault(k, set()).add(len(found))
                    if orientation == TopAbs_INTERNAL:
                        self.internal.setdefault(k, []).append(i)
                found.append(i)
                explorer.Next()
            self.of_face.append(found)

    def boundary(self, k: int) -> set[int]:
        """The indices of face k's boundary edges (neither INTERNAL nor EXTERNAL)."""
        off = self.off_boundary.get(k, ())
        return {i for position, i in enumerate(self.of_face[k - 1]) if position not in off}


def extremes(shape, manifest: Manifest, tolerance: float, walked: FaceEdges | None = None) -> dict:
    """The smallest edge and face and the loosest vertex and edge of the repaired shape,
    each with its index, size and sources; `thin_faces`: faces narrower than the
    tolerance (width = 2 x area / perimeter, a strip's width), real features to list,
    as `short_edges` are; `over_tolerance`: vertices and edges whose OCCT tolerance is
    above the modelling tolerance (none should be)."""
    from OCP.BRep import BRep_Tool
    from OCP.TopoDS import TopoDS

    out: dict = {}
    if manifest.edges:
        e = min(manifest.edges, key=lambda e: (e.length, e.index))
        out["smallest_edge"] = {"edge": e.index, "length_mm": round(e.length, 6), "midpoint": _rounded(e.midpoint),
                                "sources": _names(e.sources)}
    walked = walked or FaceEdges(shape)
    edges, faces, vertices = walked.edges, walked.faces, walked.vertices
    widths = []
    for k in range(1, faces.Extent() + 1):
        boundary = walked.boundary(k)
        perimeter = sum(manifest.edge(i).length for i in boundary)
        area = manifest.face(k).area
        widths.append((2 * area / perimeter if perimeter > 0 else 0.0, k))
    if manifest.faces:
        f = min(manifest.faces, key=lambda f: (f.area, f.index))
        out["smallest_face"] = {"face": f.index, "area_mm2": round(f.area, 3), "centroid": _rounded(f.centroid),
                                "sources": _names(f.sources)}
        width, k = min(widths)
        out["narrowest_face"] = {"face": k, "width_mm": round(width, 6), "centroid": _rounded(manifest.face(k).centroid),
                                 "sources": _names(manifest.face(k).sources)}
    out["thin_faces"] = [{"face": k, "width_mm": round(w, 6), "centroid": _rounded(manifest.face(k).centroid),
                          "sources": _names(manifest.face(k).sources)} for w, k in sorted(widths) if w < tolerance]
    loosest = {}
    for kind, table, tolerance_of, key in (("vertex", vertices, lambda s: BRep_Tool.Tolerance_s(TopoDS.Vertex_s(s)), "vertex"),
                                           ("edge", edges, lambda s: BRep_Tool.Tolerance_s(TopoDS.Edge_s(s)), "edge")):
        values = [(tolerance_of(table.FindKey(i)), i) for i in range(1, table.Extent() + 1)]
        if not values:
            continue
        value, i = max(values, key=lambda v: (v[0], -v[1]))
        entry = manifest.vertex(i) if kind == "vertex" else manifest.edge(i)
        where = entry.xyz if kind == "vertex" else entry.midpoint
        loosest[kind] = {key: i, "tolerance_mm": round(value, 6), "xyz" if kind == "vertex" else "midpoint": _rounded(where),
                         "sources": _names(entry.sources)}
        loosest[kind + "_over"] = [i for v, i in values if v > tolerance]
    out["largest_vertex_tolerance"] = loosest.get("vertex")
    out["largest_edge_tolerance"] = loosest.get("edge")
    out["over_tolerance"] = {"vertices": loosest.get("vertex_over", []), "edges": loosest.get("edge_over", [])}
    return out


def _rounded(xyz) -> list[float]:
    return [round(c, 3) for c in xyz]


def _names(sources) -> list[str]:
    return [f"{s.kind} {s.id}" for s in sources]


def extreme_warnings(found: dict, tolerance: float) -> list[str]:
    out = []
    for f in found.get("thin_faces", [])[:SHOWN]:
        out.append(f"face {f['face']} ({', '.join(f['sources']) or 'no source'}): {f['width_mm']:.3g} mm wide, "
                   f"below the {tolerance:g} mm tolerance: a real narrow feature or a sliver")
    over = found.get("over_tolerance", {})
    if over.get("vertices") or over.get("edges"):
        out.append(f"{len(over.get('vertices', []))} vertex(es) and {len(over.get('edges', []))} edge(s) carry an OCCT "
                   f"tolerance above the {tolerance:g} mm modelling tolerance (repair-report.json extremes)")
    return out


SHARP_DEG = 10.0
"""Two edges of one face meeting at less than this angle force an element angle below it."""


def sharp_corners(shape, manifest: Manifest, limit_deg: float = SHARP_DEG, walked: FaceEdges | None = None) -> list[dict]:
    """Every vertex where two edges of one face (boundary or embedded) leave at less than
    `limit_deg` to each other, sharpest first: a real feature of the geometry (a roof
    edge crossing a flange at 6 degrees) that no mesh can give good elements at. Each
    with the face, the edges, their sources and the place.

    The edges' directions at their ends are first taken from their chords where an edge
    is straight (`_rough_ends`); only at a vertex where two of them are within a degree
    more than the angles looked at are the curves' own tangents taken (BRepAdaptor: 3 of
    the 30 x 30 grid's 5 s here, for 130,000 edges)."""
    walked = walked or FaceEdges(shape)
    edges, vertices, faces = walked.edges, walked.vertices, walked.faces
    exact_ends = _edge_ends_reader(vertices)
    rough = _rough_ends(edges, vertices, manifest, exact_ends)
    exact: dict[int, list[tuple[int, np.ndarray]]] = {}
    # pairs whose cosine is below this are far from sharp: their angle is not computed
    # (a degree of margin, so that the angle's own test decides every pair near the limit)
    wide = math.cos(math.radians(min(180.0, limit_deg + 1.0)))
    rough_wide = math.cos(math.radians(min(180.0, limit_deg + 2.0)))  # a chord is its line's direction to 1e-9
    found = []
    for k in range(1, faces.Extent() + 1):
        at: dict[int, list[tuple[int, np.ndarray]]] = {}
        for e in set(walked.of_face[k - 1]):
            for vertex, direction in rough[e]:
                at.setdefault(vertex, []).append((e, direction))
        for vertex, leaving in at.items():
            if not _any_close(leaving, rough_wide):
                continue
            for e, _ in leaving:
                if e not in exact:
                    exact[e] = exact_ends(edges.FindKey(e))
            leaving = [(e, d) for e in dict.fromkeys(e for e, _ in leaving) for v, d in exact[e] if v == vertex]
            for i in range(len(leaving)):
                for j in range(i + 1, len(leaving)):
                    (ea, da), (eb, db) = leaving[i], leaving[j]
                    if ea == eb:
                        continue
                    cosine = da @ db
                    if cosine < wide:
                        continue
                    angle = float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))
                    if angle < limit_deg:
                        found.append((angle, k, vertex, ea, eb))
    found.sort()
    out = []
    for angle, face, vertex, ea, eb in found:
        out.append({"angle_deg": round(angle, 3), "vertex": vertex, "xyz": list(manifest.vertices[vertex - 1].xyz),
                    "face": face, "face_sources": [f"{s.kind} {s.id}" for s in manifest.face(face).sources],
                    "edges": [ea, eb],
                    "edge_sources": sorted({f"{s.kind} {s.id}" for e in (ea, eb) for s in manifest.edge(e).sources})})
    return out


def _any_close(leaving: list[tuple[int, np.ndarray]], wide: float) -> bool:
    """Whether two of the (edge, direction) pairs, of different edges, have a cosine of at least `wide`."""
    for i in range(len(leaving)):
        ea, da = leaving[i]
        for j in range(i + 1, len(leaving)):
            eb, db = leaving[j]
            if ea != eb and da @ db >= wide:
                return True
    return False


STRAIGHT = 1e-6
"""An edge as long as its vertices' chord, with its midpoint on it, to this share of its
length (and `STRAIGHT_SLACK` mm, the manifest's rounding) is straight enough for the
chord to stand for its direction: a bend or a vertex off the curve that small turns the
ends by at most 4 x (STRAIGHT + STRAIGHT_SLACK / length) radians, under 0.05 degree for
the `STRAIGHT_MIN` mm edges, where the test leaves a degree."""
STRAIGHT_SLACK = 2e-6
STRAIGHT_MIN = 0.01


def _rough_ends(edges, vertices, manifest: Manifest, exact_ends) -> dict[int, list[tuple[int, np.ndarray]]]:
    """edge -> [(vertex index, unit direction leaving it along the edge)] at both ends, as
    `_edge_ends_reader` gives them, but for a straight edge (`STRAIGHT`) its chord's
    direction, from the vertices' positions (the manifest's), in numpy: good enough to
    tell the pairs far from sharp, not for the angles reported."""
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS

    n = edges.Extent()
    ends = np.zeros((n, 2), dtype=np.int64)
    for i in range(1, n + 1):
        e = TopoDS.Edge_s(edges.FindKey(i))
        first, last = TopExp.FirstVertex_s(e), TopExp.LastVertex_s(e)
        ends[i - 1] = (0 if first.IsNull() else vertices.FindIndex(first), 0 if last.IsNull() else vertices.FindIndex(last))
    xyz = np.array([[0.0, 0.0, 0.0]] + [v.xyz for v in manifest.vertices], dtype=float)
    length = np.array([e.length for e in manifest.edges], dtype=float)
    middle = np.array([e.midpoint for e in manifest.edges], dtype=float).reshape(-1, 3)
    a, b = xyz[ends[:, 0]], xyz[ends[:, 1]]
    chord = np.linalg.norm(b - a, axis=1)
    off = np.linalg.norm(middle - 0.5 * (a + b), axis=1)
    slack = STRAIGHT * length + STRAIGHT_SLACK
    straight = ((ends > 0).all(axis=1) & (ends[:, 0] != ends[:, 1]) & (length >= STRAIGHT_MIN)
                & (np.abs(length - chord) <= slack) & (off <= slack))
    direction = (b - a) / np.where(chord > 0, chord, 1.0)[:, None]
    out: dict[int, list[tuple[int, np.ndarray]]] = {}
    for i in range(1, n + 1):
        if straight[i - 1]:
            d = direction[i - 1]
            out[i] = [(int(ends[i - 1, 0]), d), (int(ends[i - 1, 1]), -d)]
        else:
            out[i] = exact_ends(edges.FindKey(i))
    return out


def _edge_ends_reader(vertices):
    """edge -> [(vertex index, unit tangent leaving the vertex along the edge)] at both ends."""
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.gp import gp_Pnt, gp_Vec
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS

    def ends_of(edge) -> list[tuple[int, np.ndarray]]:
        e = TopoDS.Edge_s(edge)
        curve = BRepAdaptor_Curve(e)
        out = []
        for t, vertex, sign in ((curve.FirstParameter(), TopExp.FirstVertex_s(e), 1.0),
                                (curve.LastParameter(), TopExp.LastVertex_s(e), -1.0)):
            p, v = gp_Pnt(), gp_Vec()
            curve.D1(t, p, v)
            d = sign * np.array([v.X(), v.Y(), v.Z()])
            n = math.sqrt(d.dot(d))  # numpy's norm of a vector, without its dispatch
            if n > 0 and not vertex.IsNull():
                out.append((vertices.FindIndex(vertex), d / n))
        return out

    return ends_of


def sharp_corner_warnings(corners: list[dict]) -> list[str]:
    out = []
    for c in corners[:SHOWN]:
        where = ", ".join(f"{v:.0f}" for v in c["xyz"])
        out.append(f"vertex {c['vertex']} at ({where}): edges of {', '.join(c['edge_sources'])} meet at "
                   f"{c['angle_deg']:.3g} deg on a face of {', '.join(c['face_sources'])}: a real sharp corner, "
                   f"elements there cannot have angles above it")
    if len(corners) > SHOWN:
        out.append(f"... {len(corners) - SHOWN} more sharp corners (repair-report.json sharp_corners)")
    return out
