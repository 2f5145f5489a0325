"""The repaired model as a cadquery Assembly: one part per plate, rod and load point.

    pip install 'shipcad[cadquery]'

    from shipcad.cadquery_bridge import repaired_assembly
    assy = repaired_assembly("out/deck")      # a folder written by `shipcad repair` or `run`
    show_object(assy)                         # CQ-editor; or ocp_vscode.show(assy)
    assy.save("deck.xml")                     # any format cadquery writes

The core of shipcad needs only OpenCASCADE (`cadquery-ocp`); cadquery itself, with
its optimisers, JIT and viewers, is an extra for this bridge. Parts are named as the
mesh groups are (`plate:17`, `rod:3`, `point:126`), faces keep the BREP's own
geometry (nothing is re-fused), and each part's faces are those the manifest says
came from that plate, in manifest order: a cadquery script can select a plate by
name and work on exactly what will be meshed.
"""
from __future__ import annotations

from pathlib import Path

from mesher import manifest as manifest_io

from .errors import InputError, ShipcadError

ROLE_COLOURS = {
    "regular": (0.62, 0.68, 0.74),
    "flange": (0.45, 0.58, 0.75),
    "web_strip": (0.85, 0.62, 0.35),
    "warped": (0.55, 0.75, 0.55),
}
ROD_COLOUR = (0.15, 0.15, 0.15)
POINT_COLOUR = (0.85, 0.1, 0.1)


def _cadquery():
    try:
        import cadquery
    except ImportError:
        raise ShipcadError("the cadquery bridge needs cadquery: pip install 'shipcad[cadquery]'") from None
    return cadquery


def repaired_parts(folder: str | Path) -> dict[str, dict]:
    """Part name -> {"kind", "id", "shapes": [TopoDS_Shape...], "role"}, from the
    folder's BREP and manifest (no cadquery needed)."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS_Shape
    from OCP.TopTools import TopTools_IndexedMapOfShape

    folder = Path(folder)
    try:
        manifest = manifest_io.read(folder / "manifest.json")
    except (OSError, manifest_io.ManifestError) as exc:
        raise InputError(f"no readable manifest.json ({exc})", str(folder)) from None
    shape = TopoDS_Shape()
    brep = folder / "geometry.brep"
    if not brep.is_file() or not BRepTools.Read_s(shape, str(brep), BRep_Builder()) or shape.IsNull():
        raise InputError("no readable geometry.brep", str(folder))

    def mapped(kind):
        found = TopTools_IndexedMapOfShape()
        TopExp.MapShapes_s(shape, kind, found)
        return found

    faces, edges, vertices = mapped(TopAbs_FACE), mapped(TopAbs_EDGE), mapped(TopAbs_VERTEX)
    if faces.Extent() != len(manifest.faces):
        raise InputError(f"geometry.brep has {faces.Extent()} faces, manifest.json {len(manifest.faces)}",
                         str(folder))
    parts: dict[str, dict] = {}

    def part(kind, ident, role=None):
        return parts.setdefault(f"{kind}:{ident}", {"kind": kind, "id": ident, "role": role, "shapes": []})

    for f in manifest.faces:
        plates = [s for s in f.sources if s.kind == "plate"] or f.sources[:1]
        owner = min(plates, key=lambda s: s.id)  # a face merged from overlapping plates goes with the lowest id
        part("plate", owner.id, f.role)["shapes"].append(faces.FindKey(f.index))
    for e in manifest.edges:
        if e.rod is not None:
            part("rod", e.rod)["shapes"].append(edges.FindKey(e.index))
    for v in manifest.vertices:
        for s in v.sources:
            if s.kind == "response_point":
                part("point", s.id)["shapes"].append(vertices.FindKey(v.index))
    order = {"plate": 0, "rod": 1, "point": 2}
    return dict(sorted(parts.items(), key=lambda kv: (order[kv[1]["kind"]], kv[1]["id"])))


def repaired_assembly(folder: str | Path, name: str | None = None):
    """A `cadquery.Assembly` of the repaired folder: one coloured, named part per
    plate (its faces), rod (its edges) and response point (its vertex)."""
    cq = _cadquery()
    parts = repaired_parts(folder)
    assy = cq.Assembly(name=name or Path(folder).resolve().name)
    for part_name, part in parts.items():
        shapes = [cq.Shape.cast(s) for s in part["shapes"]]
        if part["kind"] == "plate":
            colour = ROLE_COLOURS.get(part["role"], ROLE_COLOURS["regular"])
        else:
            colour = ROD_COLOUR if part["kind"] == "rod" else POINT_COLOUR
        assy.add(cq.Compound.makeCompound(shapes), name=part_name, color=cq.Color(*colour, 1.0))
    return assy
