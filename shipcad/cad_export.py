"""The repaired model for other CAD tools and meshers: STEP, IGES and a BREP in shells.

The BREP keeps a stiffener ending inside a plate and a response point as INTERNAL
sub-shapes of the plate's face. STEP and IGES have no place for them, so the shape
these files get is split first (`exchange_split.split_for_exchange`) so that every
junction and load point is on a face's boundary, and its faces go in shells
(`exchange_shells`). The pieces of one BREP face carry its plates' name
(`plate:17/face:12.1`, `.2`, ...), and the manifest's `step` section says which BREP
face each named STEP face is (a piece of).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import GeometryError
from .exchange_shells import manifold_shells
from .exchange_split import split_for_exchange


def read_cad_file(path: str | Path):
    """(shape, face names or None) of a `.brep`, `.step`/`.stp` or `.iges`/`.igs` file,
    read with OCCT's own readers (names as the file gives them, in `TopExp::MapShapes`
    face order)."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepTools import BRepTools
    from OCP.TopoDS import TopoDS_Shape

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".brep":
        shape = TopoDS_Shape()
        if not BRepTools.Read_s(shape, str(path), BRep_Builder()):
            raise ValueError(f"{path}: not readable as BREP")
        return shape, None
    if suffix in (".step", ".stp", ".iges", ".igs"):
        return _read_exchange(path, step=suffix in (".step", ".stp"))
    raise ValueError(f"{path}: unknown CAD format {suffix!r}")


def _read_exchange(path: Path, step: bool):
    """The shape OCCT's STEP or IGES reader makes of the file, and each face's name as
    the file gives it (the entity the face was made from, through the transfer)."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.IGESControl import IGESControl_Reader
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape

    reader = STEPControl_Reader() if step else IGESControl_Reader()
    if reader.ReadFile(str(path)) != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise ValueError(f"{path}: not readable")
    reader.TransferRoots()
    shape = reader.OneShape()
    transfer = reader.WS().TransferReader()
    faces = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, TopAbs_FACE, faces)
    names = []
    for i in range(1, faces.Extent() + 1):
        entity = transfer.EntityFromShapeResult(faces.FindKey(i), 1)
        names.append(_entity_name(entity))
    return shape, names


def _entity_name(entity) -> str:
    if entity is None:
        return ""
    if hasattr(entity, "NameValue"):  # IGES: the entity's name property
        name = entity.NameValue()
        return name.ToCString() if name is not None else ""
    name = entity.Name() if hasattr(entity, "Name") else None
    return name.ToCString() if name is not None else ""


# -- names and colours

KIND_COLOURS = {
    "plating": (0.62, 0.68, 0.74),
    "web": (0.85, 0.62, 0.35),
    "flange": (0.45, 0.58, 0.75),
}
"""Colour (RGB 0..1) of each kind of face in the STEP and IGES files."""


def face_kind(role: str) -> str:
    return {"web_strip": "web", "flange": "flange"}.get(role, "plating")


def face_names(manifest, origin: list[int]) -> list[str]:
    """`<plates>/face:<index>` for each split face (its BREP face `origin[k]`), with
    `.<piece>` where that BREP face was split (pieces numbered in split order)."""
    pieces: dict[int, int] = {}
    for k in origin:
        pieces[k] = pieces.get(k, 0) + 1
    seen: dict[int, int] = {}
    names = []
    for k in origin:
        entry = manifest.face(k)
        plates = sorted({s.id for s in entry.sources if s.kind == "plate"})
        owner = "+".join(f"plate:{p}" for p in plates) or "+".join(f"{s.kind}:{s.id}" for s in entry.sources)
        seen[k] = seen.get(k, 0) + 1
        names.append(f"{owner}/face:{k}" + (f".{seen[k]}" if pieces[k] > 1 else ""))
    return names


def exchange_document(shape, manifest, tolerance: float):
    """The XCAF document the STEP and IGES writers take: the split shape in connected
    shells, every face named and coloured; the `StepFace` list in file order; and how
    many inner edges and vertices stayed inside a face (the file lacks them)."""
    doc, faces, left_inside, _ = exchange_parts(shape, manifest, tolerance)
    return doc, faces, left_inside


def exchange_parts(shape, manifest, tolerance: float, coloured: bool = True):
    """`exchange_document`'s three, and the `exchange_shells.shell_patches` of the shape
    in connected shells the document holds. `coloured`: the faces' colours set in the
    document (the STEP's are put on its text instead: `StepToWrite.colours`)."""
    layout = exchange_layout(shape, manifest, tolerance)
    doc = _document(layout, manifest.model, manifest if coloured else None)
    return doc, layout.faces, layout.left_inside, layout.patches


@dataclass
class ExchangeLayout:
    """The shape the exchange files get, and what is known of its faces."""

    shelled: object
    """The split shape in one shell per connected set of faces, beside its loose edges
    and vertices (`exchange_shells.shells_of_groups`)."""
    faces: list
    """`StepFace`s in file order (shell after shell, each shell's faces in order)."""
    left_inside: int
    patches: list
    """`exchange_shells.shell_patches` of `shelled`."""


def exchange_layout(shape, manifest, tolerance: float) -> ExchangeLayout:
    """`shape` split for exchange and put in shells, its faces named."""
    from mesher.manifest import StepFace

    from .exchange_shells import shell_patches, shells_of_groups
    from .exchange_split import split_and_walk

    split, origin, info, walk = split_and_walk(shape, tolerance)
    groups = walk.connected_groups()
    shelled = shells_of_groups(split, walk, groups)
    in_file_order = [k for group in groups for k in group]  # the shells' faces, shell after shell
    origin = [origin[k - 1] for k in in_file_order]
    names = face_names(manifest, origin)
    return ExchangeLayout(shelled, [StepFace(name=n, face=k) for n, k in zip(names, origin)], info["left_inside"],
                          shell_patches(walk, groups))


def _document(layout: ExchangeLayout, model: str | None, coloured_by=None):
    """The XCAF document OCCT's STEP and IGES writers take: `layout.shelled`, every face
    named; with `coloured_by` (the manifest), every face coloured by its kind."""
    from OCP.Quantity import Quantity_Color, Quantity_TypeOfColor
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopAbs import TopAbs_SHELL
    from OCP.TopoDS import TopoDS_Iterator
    from OCP.XCAFDoc import XCAFDoc_ColorType, XCAFDoc_DocumentTool

    doc = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    colours = XCAFDoc_DocumentTool.ColorTool_s(doc.Main())
    label = shapes.AddShape(layout.shelled, False)
    TDataStd_Name.Set_s(label, TCollection_ExtendedString(model or "shipcad"))
    kind_colours = {kind: Quantity_Color(*rgb, Quantity_TypeOfColor.Quantity_TOC_RGB) for kind, rgb in KIND_COLOURS.items()}
    surface = XCAFDoc_ColorType.XCAFDoc_ColorSurf
    faces = iter(layout.faces)
    children = TopoDS_Iterator(layout.shelled)
    i = 0
    while children.More():
        if children.Value().ShapeType() == TopAbs_SHELL:
            shell_faces = TopoDS_Iterator(children.Value())
            while shell_faces.More():
                face = next(faces)
                i += 1
                sub = shapes.AddSubShape(label, shell_faces.Value())
                if sub.IsNull():
                    raise GeometryError(f"face {i} of the exchange shape has no label")
                TDataStd_Name.Set_s(sub, TCollection_ExtendedString(face.name))
                if coloured_by is not None:
                    colours.SetColor(sub, kind_colours[face_kind(coloured_by.face(face.face).role)], surface)
                shell_faces.Next()
        children.Next()
    return doc


@dataclass
class StepToWrite:
    """A repaired shape's STEP file (AP214), made in two steps so that a caller can drop
    the shape and the manifest in between: `prepare_step` builds what the file needs of
    them (the split faces in connected shells, each named, and their colours) and knows
    the file's faces; `write` writes it.

    Where `exchange_step_writer` writes every kind of geometry the shape holds (planes,
    the Bezier faces of warped plates, lines, circles, polynomial B-spline curves: every
    repaired model so far), it writes the file's text straight from the shape, face by
    face, the same bytes as OCCT's writer (30 x 30 grid: 7.9 s and 7 MB, against 14.5 s
    and 600 MB). Otherwise the shape goes
    through an XCAF document to OCCT's writer, whose transfer holds the shape, the
    document and the map from every sub-shape to its entities beside the entities,
    and builds the file's text in memory whole before writing it; the document and
    that map are let go before the text is built."""

    doc: object
    """The XCAF document for OCCT's writer; None where the text is written from `layout`."""
    faces: list
    """`StepFace`s in file order."""
    left_inside: int
    patches: list | None
    """`exchange_shells.shell_patches` of the document's shape."""
    colours: dict | None = None
    """Face name -> the sRGB colour of its kind, put on the written text
    (`exchange_step_text.colour_records`) rather than by the writer."""
    layout: ExchangeLayout | None = None
    """The shape to write with `exchange_step_writer` (None once written)."""
    model: str = "shipcad"
    uncertainty: float = 0.0
    """The file's declared uncertainty (the shape's loosest tolerance)."""

    def step_faces(self, file: str):
        """The manifest's `step` section for this file, written under the name `file`."""
        from mesher.manifest import StepFaces

        return StepFaces(file=file, faces=self.faces, left_inside=self.left_inside)

    def write(self, path: Path):
        """Write the file (atomically; the same input, the same bytes); returns
        `step_faces`. Once only: what it was written from is let go."""
        from .exchange_step_writer import Unsupported, write_step_text
        from .exchange_step_text import regroup_shells
        from .outputs import _strip_timestamp, atomic_path

        if self.doc is None and self.layout is None:
            raise GeometryError(f"cannot write {path}: its document was written and let go")
        face_names = [f.name for f in self.faces]
        names = _names_by_shell(face_names, self.patches)
        with atomic_path(path) as tmp:
            staged = tmp.with_name(tmp.name.removesuffix(".tmp") + ".shells.tmp")  # a leftover the next command removes
            try:
                if self.layout is not None:
                    layout, self.layout = self.layout, None
                    try:
                        write_step_text(staged, layout.shelled, face_names, self.model, self.uncertainty)
                        written = names is not None and regroup_shells(staged, tmp, self.patches, names, self.colours)
                    except Unsupported:
                        written = False
                    if not written:  # OCCT's writer, from the same shape
                        self.doc = _document(layout, self.model)
                    del layout
                if self.doc is not None:
                    self._write_with_occt(path, tmp, staged, names)
            finally:
                staged.unlink(missing_ok=True)
            _strip_timestamp(tmp)
        return self.step_faces(Path(path).name)

    def _write_with_occt(self, path: Path, tmp: Path, staged: Path, names) -> None:
        """Transfer the document to OCCT's STEP entities, let the document go, and write `tmp`."""
        from OCP.IFSelect import IFSelect_ReturnStatus
        from OCP.STEPCAFControl import STEPCAFControl_Writer
        from OCP.STEPControl import STEPControl_AsIs

        from .exchange_step_text import colour_faces, regroup_shells

        writer = STEPCAFControl_Writer()
        writer.SetNameMode(True)
        writer.SetColorMode(self.colours is None)  # else the faces are coloured on the text
        if not writer.Transfer(self.doc, STEPControl_AsIs):
            raise GeometryError(f"cannot write {path}")
        # the names (and the writer's colours) are in the entities now: the shapes and the map to them go
        self.doc = None
        writer.ChangeWriter().WS().TransferWriter().Clear(-1)

        def write(target: Path) -> None:
            if writer.Write(str(target)) != IFSelect_ReturnStatus.IFSelect_RetDone:
                raise GeometryError(f"cannot write {path}")

        # the writer's shells regrouped into manifold patches on the file's text; where the file
        # is not laid out as expected, on the transferred model (the same bytes, 2 ms a shell slower)
        regrouped = False
        if names is not None:
            write(staged)
            regrouped = regroup_shells(staged, tmp, self.patches, names, self.colours)
        if not regrouped:
            step_shells_as_patches(writer.ChangeWriter().Model())
            if self.colours is None:
                write(tmp)
            else:
                write(staged)
                if not colour_faces(staged, tmp, self.colours):
                    raise GeometryError(f"cannot write {path}: its faces are not where they were written")


def prepare_step(shape, manifest, tolerance: float, colours_by_writer: bool = False,
                 own_writer: bool = True) -> StepToWrite:
    """The STEP file of the shape split for exchange (`split_for_exchange`: every inner
    edge and vertex on a face boundary), every face carrying its name
    (`plate:17/face:12`), then the colour of its kind (plating, web, flange) on the
    written text. The faces go in one open shell per manifold patch, the patches of a
    connected set of faces in one surface model (`step_shells_as_patches`). Its faces
    (`StepToWrite.step_faces`) are the manifest's `step` section: the file's faces in the
    order written, and `left_inside`, the inner edges and vertices the split could not
    put on a face boundary (the file lacks them; none on any model measured). Sets the
    kernel's STEP parameters, which OCCT's writer needs: nothing else may write a STEP
    or IGES file in between. `colours_by_writer`: OCCT's writer colours the faces itself,
    as it did before (slower; the same colours, read back); `own_writer`: False to go
    through OCCT's writer where `exchange_step_writer` could write the file (the same
    bytes; for the tests that compare them)."""
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Controller

    from .outputs import _loosest_tolerance, _quiet_kernel_messages
    from mesher.resources import collector_paused

    _quiet_kernel_messages()
    STEPCAFControl_Controller.Init_s()  # the parameters below exist only once it has run (else the first
    Interface_Static.SetCVal_s("write.step.schema", "AP214IS")  # file a process writes has no face names)
    Interface_Static.SetIVal_s("write.precision.mode", 2)  # the declared uncertainty: the loosest tolerance
    uncertainty = _loosest_tolerance(shape)
    Interface_Static.SetRVal_s("write.precision.val", uncertainty)
    # no p-curves (an edge's 2D curve on each of its faces: 230,172 PCURVE entities with their 2D
    # lines, 40 % of the 30 x 30 grid's file): every reader rebuilds them from the 3D curve and the
    # surface, and they cost half the writer's time and memory (15 x 15 grid: 7.4 -> 4.2 s, 425 -> 239 MB)
    Interface_Static.SetIVal_s("write.surfacecurve.mode", 0)
    if not Interface_Static.SetIVal_s("write.stepcaf.subshapes.name", 1):
        raise GeometryError("OCCT's STEP writer has no write.stepcaf.subshapes.name: the faces would have no names")
    model = manifest.model or "shipcad"
    with collector_paused():  # the walk's lists and the faces' names: no cycles among them
        layout = exchange_layout(shape, manifest, tolerance)
        colours = None if colours_by_writer else face_colours(layout.faces, manifest)
        step = StepToWrite(None, layout.faces, layout.left_inside, layout.patches, colours, layout, model, uncertainty)
        if colours_by_writer or not own_writer:  # else `write` takes OCCT's writer if ours meets what it does not write
            step.layout = None
            step.doc = _document(layout, model, manifest if colours_by_writer else None)
    return step


def face_colours(faces, manifest) -> dict[str, tuple[float, float, float]]:
    """STEP face name -> the colour of its kind (`KIND_COLOURS`), as the STEP writer puts
    it in the file: sRGB, from OCCT's colour of those values (single precision)."""
    from OCP.Quantity import Quantity_Color, Quantity_TypeOfColor

    srgb = {kind: tuple(Quantity_Color(*rgb, Quantity_TypeOfColor.Quantity_TOC_RGB).Values(
        Quantity_TypeOfColor.Quantity_TOC_sRGB)) for kind, rgb in KIND_COLOURS.items()}
    return {f.name: srgb[face_kind(manifest.face(f.face).role)] for f in faces}


def _names_by_shell(names: list[str], patches) -> list[list[str]] | None:
    """The face names split shell by shell (the shells' faces follow each other in `names`)."""
    if patches is None:
        return None
    sizes = [sum(len(p) for p in shell) for shell in patches]
    if sum(sizes) != len(names):
        return None
    out, start = [], 0
    for size in sizes:
        out.append(names[start:start + size])
        start += size
    return out


def step_shells_as_patches(model) -> int:
    """Regroup the faces of every open shell of a transferred STEP model (`StepData_StepModel`,
    after `Transfer`, before `Write`) into one open shell per manifold patch, all in the
    shell-based surface model that held them. Returns the number of open shells made.

    The writer puts one open shell per connected set of faces (`connected_shells`), so
    that every edge its faces share is one entity. OCCT's STEP reader then splits each
    shell at its junction edges (three or more faces) and glues the pieces back
    (`ShapeFix_Shell::FixFaceOrientation`); up to OCCT 7.6 (FreeCAD 0.20) the glueing
    keeps adding pieces to a shell once one piece was added, so a shell may get pieces
    it does not touch, and FreeCAD reads it "Not connected" (deck_panel with its
    half-flanges cut: web 7's two half-flanges, ten faces, in the deck's shell).
    Shells the reader need not split leave it nothing to glue; since they stay in one
    surface model, the reader still shares their edges (separate surface models, or
    the writer's own shells, duplicate every edge: `BOPAlgo SelfIntersect`)."""
    from OCP.StepShape import (StepShape_HArray1OfFace, StepShape_HArray1OfShell, StepShape_OpenShell,
                               StepShape_Shell, StepShape_ShellBasedSurfaceModel)
    from OCP.TCollection import TCollection_HAsciiString

    found = model.Entities()
    found.SelectType(StepShape_ShellBasedSurfaceModel.get_type_descriptor_s(), True)
    surface_models = []
    while found.More():
        surface_models.append(found.Value())
        found.Next()
    made = 0
    for sbsm in surface_models:
        boundary = sbsm.SbsmBoundary()
        shells = []
        for k in range(1, boundary.Length() + 1):
            shell = boundary.Value(k).OpenShell()
            if shell is None:  # a closed shell: left as it is
                shells.append(boundary.Value(k))
                continue
            faces = [shell.CfsFaces().Value(i) for i in range(1, shell.NbCfsFaces() + 1)]
            for n, group in enumerate(manifold_patches([_step_face_edges(f) for f in faces])):
                array = StepShape_HArray1OfFace(1, len(group))
                for i, f in enumerate(group, start=1):
                    array.SetValue(i, faces[f])
                if n == 0:
                    shell.SetCfsFaces(array)
                    piece = shell
                else:
                    piece = StepShape_OpenShell()
                    piece.Init(TCollection_HAsciiString(""), array)
                    model.AddEntity(piece)
                select = StepShape_Shell()
                select.SetValue(piece)
                shells.append(select)
                made += 1
        array = StepShape_HArray1OfShell(1, len(shells))
        for k, select in enumerate(shells, start=1):
            array.SetValue(k, select)
        sbsm.SetSbsmBoundary(array)
    return made


def _step_face_edges(face) -> list:
    """The edge entities (`StepShape_Edge`) bounding a STEP face, in loop order."""
    out = []
    bounds = face.Bounds()
    for b in range(1, bounds.Length() + 1):
        loop = bounds.Value(b).Bound()
        if hasattr(loop, "EdgeList"):
            edges = loop.EdgeList()
            out += [edges.Value(i).EdgeElement() for i in range(1, edges.Length() + 1)]
    return out


def manifold_patches(face_edges: list[list]) -> list[list[int]]:
    """Faces (given by their edges, any hashable keys) grouped into manifold patches:
    joined across every edge exactly two faces share, as long as no edge gets more than
    two faces in one patch. Patches by their first face, faces in the given order."""
    users: dict = {}
    for f, edges in enumerate(face_edges):
        for e in edges:
            users.setdefault(e, [])
            if f not in users[e]:
                users[e].append(f)
    parent = list(range(len(face_edges)))
    uses = [{e: 1 for e in set(edges)} for edges in face_edges]

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for e, around in users.items():
        if len(around) != 2:
            continue
        a, b = root(around[0]), root(around[1])
        if a == b:
            continue
        keep, gone = min(a, b), max(a, b)
        small, large = sorted((gone, keep), key=lambda r: len(uses[r]))
        if any(n + uses[large].get(x, 0) > 2 for x, n in uses[small].items()):
            continue  # an edge would have three faces in the patch: the reader would split it there
        merged = uses[large]
        for x, n in uses[small].items():
            merged[x] = merged.get(x, 0) + n
        uses[keep], uses[gone] = merged, {}
        parent[gone] = keep
    groups: dict[int, list[int]] = {}
    for f in range(len(face_edges)):
        groups.setdefault(root(f), []).append(f)
    return sorted(groups.values(), key=lambda g: g[0])


def write_iges(path: Path, shape, manifest, tolerance: float) -> list:
    """IGES 5.3 of the split shape (as the STEP), faces as BRep entities (MSBO, type
    186/514) with their names and colours; returns the `StepFace` list in file order."""
    from OCP.IGESCAFControl import IGESCAFControl_Writer
    from OCP.IGESControl import IGESControl_Controller
    from OCP.Interface import Interface_Static

    from .outputs import _loosest_tolerance, _quiet_kernel_messages

    _quiet_kernel_messages()
    IGESControl_Controller.Init_s()
    Interface_Static.SetIVal_s("write.iges.brep.mode", 1)
    Interface_Static.SetCVal_s("write.iges.unit", "MM")
    Interface_Static.SetIVal_s("write.precision.mode", 2)  # the declared resolution: the loosest tolerance
    Interface_Static.SetRVal_s("write.precision.val", _loosest_tolerance(shape))
    doc, faces, _ = exchange_document(shape, manifest, tolerance)
    writer = IGESCAFControl_Writer()
    writer.SetNameMode(True)
    writer.SetColorMode(True)
    if not writer.Transfer(doc):
        raise GeometryError(f"cannot write {path}")
    _names_in_order(writer.Model())
    from .outputs import atomic_path

    with atomic_path(Path(path)) as tmp:
        if not writer.Write(str(tmp)):
            raise GeometryError(f"cannot write {path}")
        _fix_iges_date(tmp)
    return faces


def _names_in_order(model) -> None:
    """OCCT's IGES writer adds the faces' name entities (type 406 form 15) in an order
    that changes from run to run; put them in the order of their names."""
    def names():
        found = []
        for i in range(1, model.NbEntities() + 1):
            entity = model.Entity(i)
            if entity.TypeNumber() == 406 and entity.FormNumber() == 15:
                found.append((i, entity.Value().ToCString() if hasattr(entity, "Value") else ""))
        return found

    wanted = sorted(name for _, name in names())
    for k, name in enumerate(wanted):
        slots = names()
        target = slots[k][0]
        current = next(i for i, n in slots[k:] if n == name)
        if current != target:
            model.ChangeOrder(current, target)


def _fix_iges_date(path: Path) -> None:
    """IGES's global section carries the write time twice; fix it so the same input gives
    the same bytes (the global section's lines are fixed-width, so the date keeps its length)."""
    import re

    lines = path.read_text(encoding="latin-1").split("\n")
    for i, line in enumerate(lines):
        if len(line) >= 73 and line[72] == "G":
            lines[i] = re.sub(r"(\d{2})?\d{6}\.\d{6}", lambda m: "0" * len(m.group(0)[:-7]) + ".000000", line)
    path.write_text("\n".join(lines), encoding="latin-1")


EXTRA_FILES = ("geometry.iges", "geometry-shells.brep")


def write_extra_formats(folder: str | Path) -> dict:
    """Next to a repaired folder's geometry.brep and manifest.json: `geometry.iges` (the
    STEP's split, named and coloured faces) and `geometry-shells.brep` (the BREP's faces
    in manifold shells, `manifold_shells`). Returns what was written: file -> counts."""
    from mesher import manifest as manifest_io

    from .errors import InputError
    from .outputs import write_brep

    folder = Path(folder)
    try:
        manifest = manifest_io.read(folder / "manifest.json")
    except manifest_io.ManifestError as exc:
        raise InputError(str(exc).split(": ", 1)[-1], f"{folder}/manifest.json") from None
    try:
        shape, _ = read_cad_file(folder / manifest.geometry)
    except (OSError, ValueError):
        raise InputError("not readable as BREP", f"{folder}/{manifest.geometry}") from None
    faces = write_iges(folder / "geometry.iges", shape, manifest, manifest.tolerance)
    shelled, shells, conflicts = manifold_shells(shape)
    write_brep(folder / "geometry-shells.brep", shelled)
    return {"geometry.iges": {"faces": len(faces)},
            "geometry-shells.brep": {"shells": shells, "orientation_conflicts": conflicts}}


def main(argv=None) -> int:
    """python -m shipcad.cad_export FOLDER...: IGES and the shells BREP for repaired folders."""
    import sys

    from .errors import InputError

    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: python -m shipcad.cad_export REPAIRED_FOLDER... (writes geometry.iges, geometry-shells.brep)")
        return 0 if args else 2
    for folder in args:
        try:
            written = write_extra_formats(folder)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{folder}: " + ", ".join(f"{name} {info}" for name, info in written.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
