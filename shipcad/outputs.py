"""Writing the repair's outputs: every file to a temporary name first, then renamed."""
from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path

from mesher.export import atomic_path as mesher_atomic_path

from .errors import GeometryError, InputError


@contextmanager
def atomic_path(path: Path):
    """Yield a temporary path next to `path`; rename it into place only on success
    (the exporters' own mechanism, `mesher.export.atomic_path`, as a Path)."""
    with mesher_atomic_path(path) as tmp:
        yield Path(tmp)


def write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: Path, data) -> None:
    write_text(path, json.dumps(data, indent=1, sort_keys=False) + "\n")


def prepare_folder(folder: Path, owned: tuple[str, ...], force: bool) -> None:
    """Refuse to mix new results with old ones in a folder that already holds some."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder", f"output {folder}")
    folder.mkdir(parents=True, exist_ok=True)
    present = sorted(name for name in owned if (folder / name).exists())
    if present and not force:
        raise InputError(f"already holds {present[0]} from an earlier run; use --force to replace it",
                         f"output {folder}")
    for name in present:
        (folder / name).unlink()


def write_brep(path: Path, shape) -> None:
    from OCP.BRepTools import BRepTools

    with atomic_path(path) as tmp:
        if not BRepTools.Write_s(shape, str(tmp)):
            raise GeometryError(f"cannot write {path}")


def _quiet_kernel_messages() -> None:
    """OCCT's STEP writer prints transfer statistics on stdout; results go there."""
    from OCP.Message import Message, Message_Gravity

    printers = Message.DefaultMessenger_s().Printers()
    for i in range(1, printers.Size() + 1):
        printers.Value(i).SetTraceLevel(Message_Gravity.Message_Fail)


def write_step(path: Path, shape, names: list[str] | None = None) -> None:
    """STEP AP214 of the same shape, written through an XCAF document so that every
    face carries its name (source entity and role)."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_AsIs
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    _quiet_kernel_messages()
    Interface_Static.SetCVal_s("write.step.schema", "AP214IS")
    Interface_Static.SetIVal_s("write.stepcaf.subshapes.name", 1)
    shape = _faces_in_one_shell(shape)
    doc = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    label = shapes.AddShape(shape, False)
    TDataStd_Name.Set_s(label, TCollection_ExtendedString("shipcad"))
    if names:
        faces = TopTools_IndexedMapOfShape()
        TopExp.MapShapes_s(shape, TopAbs_FACE, faces)
        for i in range(1, faces.Extent() + 1):
            sub = shapes.AddSubShape(label, faces.FindKey(i))
            if not sub.IsNull():
                TDataStd_Name.Set_s(sub, TCollection_ExtendedString(names[i - 1]))
    writer = STEPCAFControl_Writer()
    writer.SetNameMode(True)
    if not writer.Transfer(doc, STEPControl_AsIs):
        raise GeometryError(f"cannot write {path}")
    with atomic_path(path) as tmp:
        if writer.Write(str(tmp)) != IFSelect_ReturnStatus.IFSelect_RetDone:
            raise GeometryError(f"cannot write {path}")
        _strip_timestamp(tmp)


def _faces_in_one_shell(shape):
    """STEP keeps edges shared only between faces of one shell: put the faces in one
    (open, possibly non-manifold) shell; free rod edges and vertices stay beside it."""
    from OCP.BRep import BRep_Builder
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopoDS import TopoDS_Compound, TopoDS_Iterator, TopoDS_Shell

    builder = BRep_Builder()
    shell = TopoDS_Shell()
    builder.MakeShell(shell)
    others = []
    children = TopoDS_Iterator(shape)
    while children.More():
        child = children.Value()
        if child.ShapeType() == TopAbs_FACE:
            builder.Add(shell, child)
        else:
            others.append(child)
        children.Next()
    out = TopoDS_Compound()
    builder.MakeCompound(out)
    builder.Add(out, shell)
    for child in others:
        builder.Add(out, child)
    return out


def _strip_timestamp(path: Path) -> None:
    """STEP headers carry the write time; fix it so the same input gives the same bytes."""
    import re

    text = path.read_text(encoding="latin-1")
    text = re.sub(r"(FILE_NAME\('[^']*',)'[^']*'", r"\1'1970-01-01T00:00:00'", text, count=1)
    path.write_text(text, encoding="latin-1")
