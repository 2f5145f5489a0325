"""A gmsh session for one meshing run, and the BREP import into it.

`import_brep` reads the BREP with every OCC healing option off (`HEALING_OFF`), so
that gmsh's entities are the BREP's own.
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


def import_brep(brep_path: str | Path) -> None:
    import gmsh

    path = Path(brep_path)
    if not path.is_file():
        raise MeshingError(f"{path}: no such BREP file")
    try:
        gmsh.model.occ.importShapes(str(path), highestDimOnly=False)
        gmsh.model.occ.synchronize()
    except Exception as exc:  # gmsh raises plain Exception
        raise MeshingError(f"{path}: gmsh cannot import the BREP: {one_line(exc)}") from None


def one_line(text) -> str:
    return " ".join(str(text).split())
