"""One gmsh meshing run (`run`), shared by the gmsh backends.

The steps:

1. `_session.import_brep`: the BREP into gmsh, healing off.
2. `_match.match_entities`: gmsh's entities matched to the manifest's.
3. `_sizes.size_rule`: the global element size.
4. `_constraints.apply_constraints`: embedded edges / vertices, sizes, exact
   divisions, structured faces (`_structured`).
5. `_generate.generate`: the 2D mesh with the given options, with fallbacks.
6. `_extract.extract`: gmsh's mesh -> `ShellMesh`.
"""
from __future__ import annotations

import time
from dataclasses import replace

from ..manifest import Manifest
from . import MeshOptions, MeshResult
from ._constraints import apply_constraints
from ._extract import extract
from ._generate import generate
from ._match import match_entities
from ._session import Session, import_brep, one_line
from ._sizes import size_rule


PP_FACE_LIMIT = 2000
"""Above this many faces Packing of Parallelograms is not used: its global cross field
took 8 GB on a 7,500-face model (grid 15 x 15) and more than 24 GB on 29,000 faces,
where Frontal-Delaunay for quads meshes the same model in 0.3 GB."""


def run(brep_path, manifest: Manifest, options: MeshOptions | None, defaults: dict, backend: str) -> MeshResult:
    options = options or MeshOptions()
    # the backend's own knob defaults (names without a dot) under the caller's extras
    knobs = {k: v for k, v in defaults.items() if "." not in k and k != "algorithm_1d"}
    if knobs:
        options = replace(options, extra={**knobs, **options.extra})
    progress = options.progress
    messages: list[str] = []
    stats: dict = {"backend": backend}
    t_all = time.perf_counter()
    with Session(options.threads) as session:
        if progress:
            progress("import", 0.0)
        t0 = time.perf_counter()
        import_brep(brep_path)
        model = match_entities(manifest, messages)
        stats["time_import"] = time.perf_counter() - t0
        stats["vertices_matched_by_position"] = model.vertices_matched_by_position
        h, source = size_rule(manifest, options, model)
        stats["size"] = h
        stats["size_source"] = source
        if progress:
            progress("constraints", 0.1)
        t0 = time.perf_counter()
        apply_constraints(model, h, options, messages, stats)
        stats["time_constraints"] = time.perf_counter() - t0
        opts = dict(defaults)
        if opts.get("Mesh.Algorithm") == 9 and len(manifest.faces) > PP_FACE_LIMIT \
                and "Mesh.Algorithm" not in options.extra:
            opts["Mesh.Algorithm"] = 8
            messages.append(f"{len(manifest.faces)} faces: Frontal-Delaunay for quads instead of Packing of "
                            f"Parallelograms, whose global cross field needs many GB on models this large")
        opts.update({k: v for k, v in options.extra.items() if "." in k or k in ("algorithm_1d", "optimize", "optimize_iter")})
        stats["gmsh_options"] = dict(sorted(opts.items()))
        if progress:
            progress("mesh 1D", 0.2)
        generate(opts, h, messages, stats, progress)
        if progress:
            progress("extract", 0.9)
        t0 = time.perf_counter()
        mesh = extract(model, stats)
        stats["time_extract"] = time.perf_counter() - t0
        errors = [m for m in session.log() if m.startswith("Error")]
        messages.extend(one_line(m) for m in errors[:5])
    stats["time_total"] = time.perf_counter() - t_all
    if progress:
        progress("done", 1.0)
    return MeshResult(mesh=mesh, stats=stats, messages=messages, backend=backend)
