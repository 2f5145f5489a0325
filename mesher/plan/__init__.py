"""The meshing plan, independent of any engine: what to mesh how, keyed by manifest indices.

`make_plan(manifest, topology, settings, size)` -> `MeshPlan`: the global size and
its source, per-face target sizes, per-vertex sizes, the embedded edges and
vertices of each face, exact divisions per edge (the manifest's web rule and the
structured faces' solved counts), the structured faces with their corners, each
face's algorithm class and the meshing order, with its notes and statistics.

The topology it needs (`Topology`: boundary edges per face, end vertices and end
tangents per edge) comes from the engine, which reads the BREP anyway. Nothing
here imports a mesh generator.
"""
from .counts import CountProblem, CountSolution, solve_counts
from .make import ALGORITHM_CLASSES, MeshPlan, make_plan
from .settings import PlanSettings
from .structured import Patch, face_layout
from .topology import Topology

__all__ = [
    "ALGORITHM_CLASSES",
    "CountProblem",
    "CountSolution",
    "MeshPlan",
    "Patch",
    "PlanSettings",
    "Topology",
    "face_layout",
    "make_plan",
    "solve_counts",
]
