"""gmsh options and mesh generation (`generate`), with the fallbacks taken when an
option fails (e.g. full-quad recombination on odd boundaries -> simple recombination)."""
from __future__ import annotations

import time
from typing import Any

from ..base import MeshingError
from .session import one_line
from .settings import GmshSettings


def set_options(opts: dict) -> None:
    import gmsh

    for k, v in opts.items():
        if isinstance(v, str):
            gmsh.option.setString(k, v)
        else:
            gmsh.option.setNumber(k, float(v))


def generate(opts: dict[str, Any], settings: GmshSettings, h: float, progress=None) -> tuple[list[str], dict]:
    """Mesh curves then faces with gmsh options `opts`; returns the notes and timings."""
    import gmsh

    notes: list[str] = []
    opts = dict(opts)
    opts.setdefault("Mesh.MeshSizeMax", h)  # kept here too: a fallback below sets opts again
    stats = generate_1d(opts, settings, h)
    if progress:
        progress("mesh 2D", 0.4)
    t0 = time.perf_counter()
    try:
        gmsh.model.mesh.generate(2)
    except Exception as exc:  # gmsh raises plain Exception
        notes.append(_fall_back(opts, one_line(exc)))
        try:
            gmsh.model.mesh.clear()
            _generate_1d(settings, opts)
            gmsh.model.mesh.generate(2)
        except Exception as exc2:
            raise MeshingError(f"2D meshing failed: {one_line(exc2)}") from None
    for method in settings.optimize:
        gmsh.model.mesh.optimize(method, niter=settings.optimize_iter)
    stats["time_2d"] = time.perf_counter() - t0
    return notes, stats


def generate_1d(opts: dict[str, Any], settings: GmshSettings, h: float) -> dict:
    """Set the options and mesh the curves (before the faces are meshed in groups)."""
    opts = dict(opts)
    opts.setdefault("Mesh.MeshSizeMax", h)
    set_options(opts)
    t0 = time.perf_counter()
    _generate_1d(settings, opts)
    return {"time_1d": time.perf_counter() - t0}


def curve_counts(ents) -> dict[int, int]:
    """Manifest edge -> the number of segments gmsh put on it."""
    import gmsh

    counts = {}
    for edge, tag in ents.edge_tag.items():
        _, etags, _ = gmsh.model.mesh.getElements(1, tag)
        counts[edge] = int(sum(len(t) for t in etags))
    return counts


def remesh_curves(bumped: dict[int, int], ents, settings: GmshSettings, opts: dict[str, Any]) -> None:
    """The curves' mesh again, with `bumped` (manifest edge -> segments) fixed."""
    import gmsh

    gmsh.model.mesh.clear()
    for edge in sorted(bumped):
        gmsh.model.mesh.setTransfiniteCurve(ents.edge_tag[edge], bumped[edge] + 1)
    _generate_1d(settings, opts)


def generate_group_2d(opts: dict[str, Any], settings: GmshSettings, fallback: bool,
                      any_unstructured: bool = True) -> str | None:
    """Mesh the faces left in the model (in a group's child, the curves meshed); with
    `fallback`, with the fallback options. Returns the fallback's note or None.
    `any_unstructured`: whether any of the faces is not structured (transfinite). A group
    of structured faces alone is meshed with Frontal-Delaunay for quads as the global
    algorithm, which a transfinite face does not use: Packing of Parallelograms would
    build its background mesh and cross fields for nothing (G1: 0.1 s of a 48-face
    structured group's 0.12 s). Where any face is free, the background's guiding field
    stays: it sizes even the faces meshed with an algorithm of their own (without it, G1's
    free faces got 20 more triangles)."""
    import gmsh

    note = None
    if fallback:
        opts = dict(opts)
        note = _fall_back(opts, "the first try failed")
    elif not any_unstructured and int(opts.get("Mesh.Algorithm", 9)) in GUIDED_ALGORITHMS:
        gmsh.option.setNumber("Mesh.Algorithm", 8)
    gmsh.model.mesh.generate(2)
    for method in settings.optimize:
        gmsh.model.mesh.optimize(method, niter=settings.optimize_iter)
    return note


GUIDED_ALGORITHMS = (9, 11)
"""gmsh's 2D algorithms that build a background mesh and guiding (cross) field of the
whole model before meshing any face: Packing of Parallelograms and quasi-structured quads."""


def groups_allowed(opts: dict[str, Any]) -> bool:
    """Whether faces can be meshed in groups with these options: not when meshing the
    faces changes the curves' mesh (full-quad recombination or subdivision split every
    segment) or needs the whole model (quasi-structured quads' global cross field)."""
    return (int(opts.get("Mesh.Algorithm", 9)) != 11
            and int(opts.get("Mesh.RecombinationAlgorithm", 0)) in (0, 1)
            and int(opts.get("Mesh.SubdivisionAlgorithm", 0)) == 0)


def _generate_1d(settings: GmshSettings, opts: dict) -> None:
    """The curves' mesh, with the 1D algorithm in Mesh.Algorithm for the time it takes."""
    import gmsh

    if settings.algorithm_1d is not None:
        gmsh.option.setNumber("Mesh.Algorithm", settings.algorithm_1d)
    gmsh.model.mesh.generate(1)
    if settings.algorithm_1d is not None:
        gmsh.option.setNumber("Mesh.Algorithm", opts["Mesh.Algorithm"])


def _fall_back(opts: dict, err: str) -> str:
    """Options for the second try after a failed 2D meshing (set, and put in `opts`),
    and the note that says so: full-quad recombination -> simple; otherwise -> PP."""
    import gmsh

    rec = opts.get("Mesh.RecombinationAlgorithm", 0)
    if rec not in (0, 1):
        note = (f"full-quad recombination (RecombinationAlgorithm {rec}) failed: {err}; "
                f"fell back to simple recombination")
    else:
        note = f"2D meshing with {opts.get('Mesh.Algorithm')} failed: {err}; fell back to Packing of Parallelograms"
        opts["Mesh.Algorithm"] = 9
    opts["Mesh.RecombinationAlgorithm"] = 0
    gmsh.option.setNumber("Mesh.Algorithm", opts["Mesh.Algorithm"])
    gmsh.option.setNumber("Mesh.RecombinationAlgorithm", 0)
    return note
