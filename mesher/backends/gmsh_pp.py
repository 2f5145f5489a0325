"""gmsh-pp: Packing of Parallelograms (Mesh.Algorithm 9) with simple recombination
during meshing (Mesh.RecombineAll 1, Mesh.RecombinationAlgorithm 0); web strips
are transfinite n x 1 quad strips.

`MeshOptions.extra` knobs: any gmsh option by name ("Mesh.Smoothing": 5, ...),
"transfinite_strips" (default True), "size_rule" (a factor on the manifest target).
"""
from __future__ import annotations

from . import MeshOptions, MeshResult
from ._gmsh import DEFAULTS_PP, run

DEFAULTS = dict(DEFAULTS_PP)


def mesh(brep_path, manifest, options: MeshOptions | None = None) -> MeshResult:
    return run(brep_path, manifest, options, DEFAULTS, "gmsh-pp")
