"""The gmsh engine: applies a `mesher.plan.MeshPlan` with gmsh.

- `session`: gmsh initialised for one run, the BREP imported with healing off;
- `curves_model`: a large model's whole model read as its curves alone, the faces'
  boundaries and the planes' normals read from the BREP text;
- `match`: gmsh tags <-> manifest indices, and the BREP's `Topology` read from gmsh;
- `settings`: `GmshSettings` (one typed dataclass, presets `PP` and `QQS`);
- `apply`: the plan set on the gmsh model;
- `generate`: 1D then 2D meshing, with fallbacks;
- `groups`: the faces meshed in groups in forked children after the curves, at most
  `MeshOptions.jobs` at a time, and put together (docs/engines.md);
- `extract`: gmsh's mesh handed to the shared builder `mesher.build`.

Backends (see `mesher.backends`):

- ``gmsh-pp``: Packing of Parallelograms (Mesh.Algorithm 9) with simple
  recombination during meshing; faces left unstructured use Frontal-Delaunay for
  quads per face (`GmshSettings.algorithm_free` 8); when the faces cannot be meshed
  in groups, above `settings.PP_FACE_LIMIT` faces Frontal-Delaunay for quads globally.
- ``gmsh-qqs``: gmsh's quasi-structured quads (Mesh.Algorithm 11) for every
  unstructured face, the same plan, for comparison (all quads, but finer).

Faces are structured (transfinite) where the plan says so: 4 corners, opposite
sides with equal node counts, not too skewed or stretched.
"""
from __future__ import annotations

from ..base import MeshOptions, MeshResult
from .run import run
from .settings import PP, QQS, GmshSettings

__all__ = ["GmshSettings", "PP", "QQS", "mesh_pp", "mesh_qqs"]


def mesh_pp(brep_path, manifest, options: MeshOptions | None = None) -> MeshResult:
    return run(brep_path, manifest, options, PP, "gmsh-pp")


def mesh_qqs(brep_path, manifest, options: MeshOptions | None = None) -> MeshResult:
    return run(brep_path, manifest, options, QQS, "gmsh-qqs")
