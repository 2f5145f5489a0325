"""A gmsh session for one meshing run, and the BREP import into it.

`import_brep` reads the BREP with every OCC healing option off (`HEALING_OFF`), so
that gmsh's entities are the BREP's own. Where the geometry check has just read the
same file through gmsh in the same way (`mesher.geometry_check.gmsh_properties` with
``keep``), it takes that model over (`keep_for_engine`, `take_kept`) instead of reading
the file a second time (G1: 0.2 s; the two readings give the same entities and tags).
"""
from __future__ import annotations

from pathlib import Path

from ..base import MeshingError

HEALING_OFF = (
    "Geometry.OCCFixDegenerated",
    "Geometry.OCCFixSmallEdges",
    "Geometry.OCCFixSmallFaces",
    "Geometry.OCCSewFaces",
    "Geometry.OCCMakeSolids",
)


_kept: dict | None = None
"""The model the geometry check left for the engine: its name, the file's identity, and
whether the check initialised gmsh (then the engine's session finalises it)."""
_taken_queries = None
"""gmsh's answers about the model the last `import_brep` took over, asked when it was
read (`match.ModelQueries`), or None."""
_taken_curves = None
"""The parsed file where the model the last `import_brep` took over holds its curves
alone (`curves_model`), or None."""


def file_identity(path: str | Path) -> tuple:
    resolved = Path(path).resolve()
    status = resolved.stat()
    return (str(resolved), status.st_size, status.st_mtime_ns)


def keep_for_engine(path: str | Path, model: str, initialized: bool,
                    face_edges: dict[int, list[int]] | None = None, queries=None, curves=None) -> None:
    """Leave the current gmsh model, which holds `path` read with `HEALING_OFF`, to the
    next `import_brep` of the same file; `face_edges`: the edges of each face as the
    check read them in the file's text (`brep_text.Numbering.face_edges`), checked
    against the manifest, which `import_brep` hands on; `queries`: gmsh's answers about
    the model, asked when it was read (`match.ModelQueries`; `taken_queries`); `curves`:
    the file parsed, where the model holds its curves alone (`curves_model`; `taken_curves`)."""
    global _kept
    _kept = {"model": model, "file": file_identity(path), "initialized": initialized, "face_edges": face_edges,
             "queries": queries, "curves": curves}


def kept_initialized() -> bool:
    """Whether a model is left for the engine in a gmsh the check initialised."""
    return bool(_kept and _kept["initialized"])


def discard_kept() -> None:
    """Remove the model left for the engine, if any (the check failed after reading it)."""
    import gmsh

    global _kept
    kept, _kept = _kept, None
    if kept is None or not gmsh.isInitialized():
        return
    gmsh.model.setCurrent(kept["model"])
    gmsh.model.remove()
    if kept["initialized"]:
        gmsh.finalize()


def take_kept(path: str | Path) -> tuple[bool, dict[int, list[int]] | None]:
    """Make the model left by the check of `path` the current one, in place of the
    current (empty) model, and give the faces' edges the check read with it; (False,
    None) (the left model removed) if none is left for this file."""
    import gmsh

    global _kept
    kept, _kept = _kept, None
    if kept is None:
        return False, None
    try:
        same = kept["file"] == file_identity(path)
    except OSError:
        same = False
    if not same or gmsh.model.getEntities():
        current = gmsh.model.getCurrent()
        gmsh.model.setCurrent(kept["model"])
        gmsh.model.remove()
        gmsh.model.setCurrent(current)
        return False, None
    gmsh.model.remove()
    gmsh.model.setCurrent(kept["model"])
    global _taken_queries, _taken_curves
    _taken_queries, _taken_curves = kept.get("queries"), kept.get("curves")
    return True, kept.get("face_edges")


def taken_curves():
    """The parsed file where the model the last `import_brep` took over holds its curves
    alone (`curves_model.curves_only_source`), else None; given once."""
    global _taken_curves
    curves, _taken_curves = _taken_curves, None
    return curves


def taken_queries():
    """gmsh's answers about the model the last `import_brep` took over from the check,
    asked when the file was read (`match.ModelQueries`); None where it read the file
    itself or none were asked. Given once: not held here after (the face groups'
    children are forked from this process)."""
    global _taken_queries
    queries, _taken_queries = _taken_queries, None
    return queries


class Session:
    """gmsh initialised for one meshing run (finalised on exit if we started it)."""

    def __init__(self, threads: int = 1):
        self.threads = max(1, int(threads))
        self.started = False

    def __enter__(self):
        import gmsh

        self.gmsh = gmsh
        if not gmsh.isInitialized():
            gmsh.initialize([], readConfigFiles=False, run=False, interruptible=False)
            self.started = True
        elif kept_initialized():  # the check started gmsh and left its model: ours to finalise
            self.started = True
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 2)
        gmsh.logger.start()
        gmsh.model.add("mesher")
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.MaxNumThreads1D", 1)
        gmsh.option.setNumber("Mesh.MaxNumThreads2D", self.threads)
        gmsh.option.setNumber("Mesh.RandomSeed", 1)
        for name in HEALING_OFF:
            gmsh.option.setNumber(name, 0)
        return self

    def log(self) -> list[str]:
        return list(self.gmsh.logger.get())

    def __exit__(self, *exc):
        gmsh = self.gmsh
        try:
            gmsh.logger.stop()
            gmsh.model.remove()
        finally:
            if self.started:
                gmsh.finalize()
        return False


def import_brep(brep_path: str | Path) -> dict[int, list[int]] | None:
    """The BREP read into the current model (or the check's reading of it taken over);
    returns the faces' edges the check read in its text, where it did (else None)."""
    import gmsh

    global _taken_queries, _taken_curves
    _taken_queries = _taken_curves = None
    path = Path(brep_path)
    if not path.is_file():
        raise MeshingError(f"{path}: no such BREP file")
    taken, face_edges = take_kept(path)
    if taken:
        return face_edges
    try:
        import_shapes(path)
        gmsh.model.occ.synchronize()
    except Exception as exc:  # gmsh raises plain Exception
        raise MeshingError(f"{path}: gmsh cannot import the BREP: {one_line(exc)}") from None
    return None


def whole_file(brep_path: str | Path) -> None:
    """The current model's entities replaced by the whole BREP's, where the model the
    check left holds its curves alone (`curves_model`) and the engine needs gmsh's faces."""
    import gmsh

    name = gmsh.model.getCurrent()
    gmsh.model.remove()
    gmsh.model.add(name)
    try:
        import_shapes(Path(brep_path))
        gmsh.model.occ.synchronize()
    except Exception as exc:  # gmsh raises plain Exception
        raise MeshingError(f"{Path(brep_path)}: gmsh cannot import the BREP: {one_line(exc)}") from None


def import_shapes(path) -> None:
    """`gmsh.model.occ.importShapes(path, highestDimOnly=False)`, the same C call, without
    the list of (dim, tag) pairs it returns made in Python and dropped (every caller asks
    the model for its entities afterwards): a tuple per entity. 30 x 30 grid: a face
    group's reading of its 500-face BREP 1.8 ms less (of 54 ms with the synchronize; 130
    groups), the whole model's 260,000 entities 0.24 s less. Raises gmsh's plain
    Exception, as the call does."""
    from ctypes import POINTER, byref, c_char_p, c_int, c_size_t

    import gmsh

    out, size, ierr = POINTER(c_int)(), c_size_t(), c_int()
    gmsh.lib.gmshModelOccImportShapes(c_char_p(str(path).encode()), byref(out), byref(size), c_int(0),
                                      c_char_p(b""), byref(ierr))
    if out:
        gmsh.lib.gmshFree(out)
    if ierr.value != 0:
        raise Exception(gmsh.logger.getLastError())


def one_line(text) -> str:
    return " ".join(str(text).split())
