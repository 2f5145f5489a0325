"""gmsh-qqs: gmsh's quasi-structured quad algorithm (Mesh.Algorithm 11), with the
same import and constraints as gmsh-pp (for comparison: all quads, but finer)."""
from __future__ import annotations

from . import MeshOptions, MeshResult
from ._generate import DEFAULTS_PP
from ._run import run

DEFAULTS = dict(DEFAULTS_PP)
DEFAULTS.update({"Mesh.Algorithm": 11, "Mesh.RecombineAll": 1})
DEFAULTS.pop("algorithm_free", None)  # every unstructured face quasi-structured


def mesh(brep_path, manifest, options: MeshOptions | None = None) -> MeshResult:
    return run(brep_path, manifest, options, DEFAULTS, "gmsh-qqs")
