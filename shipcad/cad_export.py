"""The repaired model for other CAD tools and meshers: STEP, IGES and a BREP in shells.

The BREP keeps a stiffener ending inside a plate and a response point as INTERNAL
sub-shapes of the plate's face. STEP and IGES have no place for them (OCCT's writers
drop INTERNAL wires and vertices), so the shape these files get is split first
(`split_for_exchange`): every face is cut along its inner edges, carried on straight
to the next edge where they end inside it, and along a chord through each inner
vertex, so that every junction and load point is on a face's boundary. The pieces of
one BREP face carry its name (`plate:17`), and all pieces of the model are listed in
the manifest's `step` section in the order the file holds them.
"""
from __future__ import annotations

from pathlib import Path


def read_cad_file(path: str | Path):
    """(shape, face names or None) of a `.brep`, `.step`/`.stp` or `.iges`/`.igs` file,
    read with OCCT's own readers (names through XCAF, in `TopExp::MapShapes` face order)."""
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
