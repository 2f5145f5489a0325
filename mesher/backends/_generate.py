"""gmsh options and mesh generation (`generate`), with the fallbacks taken when an
option fails (e.g. full-quad recombination on odd boundaries -> simple recombination)."""
from __future__ import annotations

import time

from . import MeshingError
from ._session import one_line

DEFAULTS_PP = {
    "algorithm_1d": 6,
    "algorithm_free": 8,  # faces left unstructured: Frontal-Delaunay for quads (recombined)
    "structured_min_eta": 0.8,  # structure non-web faces only when their outline is a good quad
    "Mesh.Algorithm": 9,
    "Mesh.RecombineAll": 1,
    "Mesh.RecombinationAlgorithm": 0,
    "Mesh.MeshSizeFromCurvature": 0,
    "Mesh.MeshSizeExtendFromBoundary": 1,
    "Mesh.MeshSizeFromPoints": 1,
    "Mesh.Smoothing": 1,
    "Mesh.Optimize": 0,
    "Mesh.RecombineOptimizeTopology": 5,
}


def set_options(opts: dict) -> None:
    import gmsh

    for k, v in opts.items():
        if isinstance(v, str):
            gmsh.option.setString(k, v)
        else:
            gmsh.option.setNumber(k, float(v))


def generate(opts: dict, h: float, messages: list[str], stats: dict, progress=None) -> None:
    import gmsh

    opts = dict(opts)
    opts.setdefault("Mesh.MeshSizeMax", h)
    set_options({k: v for k, v in opts.items() if "." in k})
    t0 = time.perf_counter()
    algo_1d = opts.pop("algorithm_1d", None)
    if algo_1d is not None:
        gmsh.option.setNumber("Mesh.Algorithm", algo_1d)
    gmsh.model.mesh.generate(1)
    if algo_1d is not None:
        gmsh.option.setNumber("Mesh.Algorithm", opts["Mesh.Algorithm"])
    stats["time_1d"] = time.perf_counter() - t0
    if progress:
        progress("mesh 2D", 0.4)
    t0 = time.perf_counter()
    try:
        gmsh.model.mesh.generate(2)
    except Exception as exc:
        err = one_line(exc)
        rec = opts.get("Mesh.RecombinationAlgorithm", 0)
        if rec not in (0, 1):
            messages.append(f"full-quad recombination (RecombinationAlgorithm {rec}) failed: {err}; fell back to simple recombination")
        else:
            messages.append(f"2D meshing with {opts.get('Mesh.Algorithm')} failed: {err}; fell back to Packing of Parallelograms")
            gmsh.option.setNumber("Mesh.Algorithm", 9)
        gmsh.option.setNumber("Mesh.RecombinationAlgorithm", 0)
        try:
            gmsh.model.mesh.clear()
            if algo_1d is not None:
                gmsh.option.setNumber("Mesh.Algorithm", algo_1d)
            gmsh.model.mesh.generate(1)
            gmsh.option.setNumber("Mesh.Algorithm", 9 if rec in (0, 1) else opts["Mesh.Algorithm"])
            gmsh.model.mesh.generate(2)
        except Exception as exc2:
            raise MeshingError(f"2D meshing failed: {one_line(exc2)}") from None
    for method in opts.get("optimize") or ():
        gmsh.model.mesh.optimize(str(method), niter=int(opts.get("optimize_iter", 1)))
    stats["time_2d"] = time.perf_counter() - t0
