"""gmsh-pp: Packing of Parallelograms (Mesh.Algorithm 9) with simple recombination
during meshing (Mesh.RecombineAll 1, Mesh.RecombinationAlgorithm 0); web strips
are transfinite n x 1 quad strips.

Faces are structured (transfinite) where they have 4 corners, opposite sides can be
given equal node counts, and the result is not too skewed or stretched; the other
faces are meshed with Frontal-Delaunay for quads (per face), PP for the rest.

`MeshOptions.extra` knobs: any gmsh option by name ("Mesh.Smoothing": 5, ...) and
- "transfinite": "all" (default) | "strips" | "none": which 4-cornered faces are structured;
- "size_rule": factor on the manifest target (default `_sizes.SIZE_FACTOR`);
- "width_fraction": the size is at most this x the typical plate width (default
  `_sizes.WIDTH_FRACTION`; 0 turns the cap off);
- "algorithm_free" (default 8), "algorithm_skewed", "algorithm_web": gmsh 2D algorithm
  for unstructured non-web faces / those with a poor outline / web strips (9 = global PP);
- "structured_min_eta" (default 0.8): non-web faces with a poorer outline are not structured;
- "skew_limit" (deg, 20), "aspect_limit" (3), "inflation_limit" (1.5), "corner_angle" (30),
  "narrow_aspect" (2.5), "strip_aspect" (2.5): the structured-face tests;
- "narrow_size", "notched_size", "skewed_size": local size reductions (off by default:
  they cost more than they gain on the reference models);
- "optimize": list of gmsh.model.mesh.optimize methods run after meshing (off;
  "Relocate2D" breaks conformity on warped faces, "Laplace2D" gains nothing).
"""
from __future__ import annotations

from . import MeshOptions, MeshResult
from ._generate import DEFAULTS_PP
from ._run import run

DEFAULTS = dict(DEFAULTS_PP)


def mesh(brep_path, manifest, options: MeshOptions | None = None) -> MeshResult:
    return run(brep_path, manifest, options, DEFAULTS, "gmsh-pp")
