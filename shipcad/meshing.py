"""The mesh stage as the CLI runs it: mesh a repaired folder, score it, export it.

    repaired folder -> mesher backend -> ShellMesh -> metrics -> mesh.* + report.json

When tau falls below `tau_min` (the paper's quality flag) the full-quad mesh is built
as well and written beside the first as mesh-fullquad.*; the caller exits with 3.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mesher import export
from mesher import manifest as manifest_io
from mesher.backends import DEFAULT_BACKEND, BadInputError, MeshingError
from mesher.fullquad import full_quad
from mesher.mesh import ShellMesh
from mesher.run import mesh_folder
from metrics import to_jsonable

from .errors import GeometryError, InputError
from .outputs import prepare_folder, write_json

MESH_FORMATS = ("msh", "vtu", "bdf", "inp")
DEFAULT_TAU_MIN = 95.0


@dataclass
class MeshStage:
    report: dict
    mesh: ShellMesh
    flagged: bool


def mesh_outputs(flagged: bool = True) -> tuple[str, ...]:
    names = tuple(f"mesh.{ext}" for ext in MESH_FORMATS) + ("report.json",)
    return names + tuple(f"mesh-fullquad.{ext}" for ext in MESH_FORMATS)


def score(mesh: ShellMesh, manifest) -> dict:
    """Quality, class rules, conformity, web rule and response points of one mesh."""
    from metrics import check_conformity, per_group, quality_summary

    quality = quality_summary(mesh.nodes, mesh.quads, mesh.trias)
    conformity = check_conformity(mesh.nodes, mesh.quads, mesh.trias, mesh.beams)
    names = [g.name for g in mesh.groups]
    per_plate = per_group(mesh.nodes, mesh.quads, mesh.trias,
                          np.array([names[g] for g in mesh.quad_group], dtype=object),
                          np.array([names[g] for g in mesh.tria_group], dtype=object))
    web_trias = 0
    if mesh.tria_face is not None and len(mesh.tria_face):
        web_faces = {f.index for f in manifest.faces if f.role == "web_strip"}
        web_trias = int(sum(1 for f in mesh.tria_face if int(f) in web_faces))
    points = [v for v in manifest.vertices if "response_point" in v.roles]
    missing = []
    for v in points:
        for s in v.sources:
            if s.kind == "response_point":
                node = mesh.point_nodes.get(s.id)
                if node is None or np.linalg.norm(mesh.nodes[node] - np.array(v.xyz)) > 1e-3:
                    missing.append(s.id)
    return {
        "quality": to_jsonable(quality),
        "conformity": {k: to_jsonable(v) for k, v in conformity.items() if not k.endswith(("_array", "_ids", "_pairs"))},
        "webs": web_rule(mesh, manifest),
        "triangles_on_webs": web_trias,
        "response_points": {"total": len(points), "not_nodes": sorted(missing)},
        "per_group": {k: to_jsonable(v) for k, v in per_plate.items()},
    }


def web_rule(mesh: ShellMesh, manifest) -> dict:
    """Elements across every web: each BREP edge whose element count the manifest fixes
    (1 across a web strip) must be exactly that many mesh edges: with divisions 1, one
    mesh edge joining the BREP edge's two ends (same midpoint, same length)."""
    fixed = [e for e in manifest.edges if e.divisions]
    if not fixed:
        return {"checked_edges": 0, "violations": 0}
    cells = [mesh.quads[:, [i, (i + 1) % 4]] for i in range(4)] + [mesh.trias[:, [i, (i + 1) % 3]] for i in range(3)]
    pairs = np.unique(np.sort(np.concatenate(cells), axis=1), axis=0)
    p0, p1 = mesh.nodes[pairs[:, 0]], mesh.nodes[pairs[:, 1]]
    mids = (p0 + p1) / 2
    lengths = np.linalg.norm(p1 - p0, axis=1)
    cell = 1.0  # mm: mesh edges bucketed by midpoint; a match is looked for in the 27 cells around
    buckets: dict[tuple, list[int]] = {}
    for k, key in enumerate(map(tuple, np.floor(mids / cell).astype(np.int64))):
        buckets.setdefault(key, []).append(k)
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
    violations = []
    for e in fixed:
        mid = np.array(e.midpoint)
        base = np.floor(mid / cell).astype(np.int64)
        count = 0
        for off in offsets:
            for k in buckets.get((base[0] + off[0], base[1] + off[1], base[2] + off[2]), ()):
                if abs(lengths[k] - e.length) <= max(1e-3, 1e-4 * e.length) and \
                        np.linalg.norm(mids[k] - mid) <= 1e-3 * e.length + 1e-6:
                    count += 1
        if count != e.divisions:
            violations.append(e.index)
    webs = sorted({f.web.web for f in manifest.faces if f.role == "web_strip"})
    return {"webs": len(webs), "checked_edges": len(fixed), "violations": len(violations),
            "violating_edges": violations[:20]}


def write_mesh(mesh: ShellMesh, folder: Path, stem: str) -> list[str]:
    written = []
    for ext in MESH_FORMATS:
        export.write(mesh, folder / f"{stem}.{ext}")
        written.append(f"{stem}.{ext}")
    return written


def mesh_stage(repaired_folder, out_folder, backend: str = DEFAULT_BACKEND, size: float | None = None,
               tau_min: float = DEFAULT_TAU_MIN, force: bool = False, progress=None,
               repair_report: dict | None = None, check_folder: bool = True) -> MeshStage:
    repaired_folder = Path(repaired_folder)
    out_folder = Path(out_folder)
    if not repaired_folder.is_dir():
        raise InputError("is not a repaired folder (run `shipcad repair` first)", str(repaired_folder))
    if not (repaired_folder / "manifest.json").exists():
        raise InputError("holds no manifest.json (run `shipcad repair` first)", str(repaired_folder))
    if size is not None and not size > 0:
        raise InputError(f"--size {size:g} must be positive", "mesh")
    try:
        manifest = manifest_io.read(repaired_folder / "manifest.json")
    except manifest_io.ManifestError as exc:
        raise InputError(str(exc), str(repaired_folder / "manifest.json")) from None
    if check_folder:
        prepare_folder(out_folder, mesh_outputs(), force)
    timings = {}
    t = time.perf_counter()
    try:
        result = mesh_folder(repaired_folder, backend=backend, size=size,
                             progress=(lambda stage, frac: progress(f"{stage} {100 * frac:.0f}%")) if progress else None)
    except (BadInputError, manifest_io.ManifestError) as exc:  # the folder's files, not the mesher, are at fault
        raise InputError(str(exc), str(repaired_folder)) from None
    except MeshingError as exc:
        raise GeometryError(f"{manifest.model}: meshing failed ({backend}): {exc}") from None
    timings["mesh"] = time.perf_counter() - t
    mesh = result.mesh

    t = time.perf_counter()
    scores = score(mesh, manifest)
    timings["score"] = time.perf_counter() - t
    tau = scores["quality"].get("tau") or 0.0
    flagged = tau < tau_min

    t = time.perf_counter()
    written = write_mesh(mesh, out_folder, "mesh")
    fullquad_scores = None
    if flagged:
        if progress:
            progress(f"tau {tau:.1f} < {tau_min:g}: building the full-quad mesh too")
        fq = full_quad(mesh)
        fullquad_scores = score(fq, manifest)
        written += write_mesh(fq, out_folder, "mesh-fullquad")
    timings["export"] = time.perf_counter() - t

    report = {
        "model": manifest.model,
        "backend": backend,
        "sizes": result.stats.get("size_rule") or result.stats.get("sizes"),
        "counts": {"nodes": int(len(mesh.nodes)), "quads": int(len(mesh.quads)), "trias": int(len(mesh.trias)),
                   "beams": int(len(mesh.beams))},
        "scores": scores,
        "quality_flag": {"raised": flagged, "tau": tau, "tau_min": tau_min},
        "fullquad": fullquad_scores,
        "backend_stats": to_jsonable(result.stats),
        "messages": list(result.messages),
        "timings_s": {k: round(v, 4) for k, v in timings.items()},
        "outputs": written + ["report.json"],
        "versions": versions(),
    }
    if repair_report is not None:
        report["repair"] = repair_report
    write_json(out_folder / "report.json", report)
    return MeshStage(report, mesh, flagged)


def versions() -> dict:
    import importlib.metadata as md

    out = {}
    for name in ("shipcad", "gmsh", "cadquery-ocp", "meshio", "numpy"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = None
    return out


def summary_lines(report: dict) -> list[str]:
    q = report["scores"]["quality"]
    c = report["scores"]["conformity"]
    w = report["scores"]["webs"]
    lines = [
        f"{report['model']} [{report['backend']}]: |T| {q.get('n_elements')} "
        f"({q.get('n_quads')} quads, {q.get('n_trias')} trias), {report['counts']['beams']} beams",
        f"  eta_bar {_fmt(q.get('eta_bar'))}  xi {_fmt(q.get('xi'))}  tau {_fmt(q.get('tau'))}  "
        f"delta {_fmt(q.get('delta'), 2)}",
        f"  hanging nodes {c.get('hanging_nodes')}, duplicate nodes {c.get('duplicate_nodes')}, "
        f"web edges off the 1-element rule {w.get('violations')}, triangles on webs "
        f"{report['scores']['triangles_on_webs']}, response points not nodes "
        f"{len(report['scores']['response_points']['not_nodes'])}",
    ]
    if report["quality_flag"]["raised"]:
        lines.append(f"  quality flag: tau {q.get('tau'):.1f} < {report['quality_flag']['tau_min']:g}; "
                     "mesh-fullquad.* written too")
    return lines


def _fmt(value, digits=1):
    return "-" if value is None else f"{value:.{digits}f}"


def load_report(folder) -> dict:
    return json.loads((Path(folder) / "report.json").read_text())
