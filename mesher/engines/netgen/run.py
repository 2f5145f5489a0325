"""One netgen meshing run (`run`): the worker process, then the shared builder.

1. The manifest, the settings and the size go into a temporary folder (always removed).
2. `python -m mesher.engines.netgen.worker` meshes there (plan, netgen, raw arrays),
   killed after `NetgenSettings.timeout` seconds; its errors come back on one line.
3. `read_raw`: its arrays -> `RawMesh`; `mesher.build.build_mesh` -> `ShellMesh`.
4. `rule_notes`: what the engine could not keep of the plan, said plainly.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ...build import RawMesh, build_mesh
from ...relocate import relocate_raw
from ...checks import divisions as division_check
from ...checks import strips_one_across
from ...grouping import rows_by_key
from ...manifest import Manifest
from ...mesh import ShellMesh
from ..base import EntityMatchError, MeshingError, MeshOptions, MeshResult, SettingsError, engine_settings
from .match import nearest
from .settings import PRESET, NetgenSettings

WORKER = "mesher.engines.netgen.worker"
BACKEND = "netgen"
ERRORS = {"EntityMatchError": EntityMatchError, "SettingsError": SettingsError}


def settings_of(options: MeshOptions, preset: NetgenSettings = PRESET) -> NetgenSettings:
    """The run's settings (`engines.base.engine_settings`)."""
    return engine_settings(options, preset, "netgen")


def run(brep_path, manifest: Manifest, options: MeshOptions | None = None) -> MeshResult:
    options = options or MeshOptions()
    settings = settings_of(options)
    progress = options.progress
    brep = Path(brep_path)
    if not brep.is_file():
        raise MeshingError(f"{brep}: no such BREP file")
    t_all = time.perf_counter()
    if progress:
        progress("netgen worker", 0.0)
    with tempfile.TemporaryDirectory(prefix="shipcad-netgen-") as tmp:
        raw, normals, info = run_worker(brep, manifest, settings, options.size, Path(tmp))
    if progress:
        progress("extract", 0.9)
    t0 = time.perf_counter()
    relocated = relocate_raw(raw, info.get("relocated", []))
    mesh = build_mesh(manifest, raw, normals)
    stats = {"backend": BACKEND, **info["stats"], "faces_relocated": relocated}
    messages = list(info["notes"])
    notes, rule_stats = rule_notes(mesh, manifest, info)
    messages += notes
    stats.update(rule_stats)
    stats["netgen_options"] = {k: v for k, v in settings.to_json().items() if k != "plan"}
    stats.update(n_nodes=len(mesh.nodes), n_quads=len(mesh.quads), n_trias=len(mesh.trias), n_beams=len(mesh.beams))
    stats["time_build"] = time.perf_counter() - t0
    stats["time_total"] = time.perf_counter() - t_all
    if progress:
        progress("done", 1.0)
    return MeshResult(mesh=mesh, stats=stats, messages=messages, backend=BACKEND)


def run_worker(brep: Path, manifest: Manifest, settings: NetgenSettings, size, tmp: Path):
    """The worker run in `tmp`; returns its `RawMesh`, the face normals and its info."""
    (tmp / "manifest.json").write_text(manifest.dumps())
    request = {"brep": str(brep.resolve()), "manifest": str(tmp / "manifest.json"),
               "settings": settings.to_json(), "size": size}
    (tmp / "request.json").write_text(json.dumps(request))
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[3])  # the folder holding the mesher package
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        proc = subprocess.run([sys.executable, "-m", WORKER, str(tmp / "request.json"), str(tmp)],
                              capture_output=True, text=True, timeout=settings.timeout, env=env)
    except subprocess.TimeoutExpired:
        raise MeshingError(f"netgen did not finish within {settings.timeout:g} s (setting timeout)") from None
    error = tmp / "error.json"
    if error.exists():
        err = json.loads(error.read_text())
        raise ERRORS.get(err["kind"], MeshingError)(err["message"])
    if proc.returncode != 0 or not (tmp / "mesh.npz").exists():
        raise MeshingError(f"the netgen worker failed (exit {proc.returncode}): {last_line(proc.stderr)}")
    with np.load(tmp / "mesh.npz") as arrays:
        raw, normals = read_raw(manifest, arrays)
    return raw, normals, json.loads((tmp / "info.json").read_text())


def last_line(text: str) -> str:
    if "No module named 'netgen'" in text:
        return "netgen-mesher is not installed (pip install 'shipcad[netgen]')"
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else "no message"


def read_raw(manifest: Manifest, a) -> tuple[RawMesh, callable]:
    """The worker's arrays -> `RawMesh` (faces and edges in manifest order) and the
    normals function the builder orients by (the worker's normal at each element)."""
    raw = RawMesh(node_ids=a["node_ids"], coords=a["coords"])
    for name, k in (("quad", 4), ("tria", 3)):
        conn, face = a[name + "s"], a[name + "_face"]
        for f, rows in rows_by_key(face):
            getattr(raw, name + "s").append((int(f), conn[rows].reshape(-1, k)))
    seg_nodes, seg_edge = a["seg_nodes"], a["seg_edge"]
    segments_of = {e: seg_nodes[rows] for e, rows in rows_by_key(seg_edge)}
    no_segments = np.zeros((0, 2), dtype=seg_nodes.dtype)
    for e in manifest.edges:
        pairs = segments_of.get(e.index, no_segments)
        if e.rod is not None and len(pairs):
            raw.beams.append((e.index, pairs))
        if "imprint_line" in e.roles:
            raw.lines.extend((s.id, pairs) for s in e.sources if s.kind == "line")
    raw.points = {int(p): int(n) for p, n in zip(a["point_ids"], a["point_nodes"])}
    return raw, face_normals(a)


def face_normals(a):
    """normals(face, points): the worker's normal of the element centred at each point.

    The builder asks per face for its quads' centres, then its triangles', in the order
    `read_raw` handed them over; anything else is matched by nearest centre."""
    coords = a["coords"]
    by_face: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    for name in ("quad", "tria"):
        conn, face, normal = a[name + "s"], a[name + "_face"], a[name + "_normal"]
        if not len(conn):
            continue
        centres = coords[np.searchsorted(a["node_ids"], conn)].mean(axis=1)
        for f, sel in rows_by_key(face):
            by_face.setdefault(int(f), []).append((centres[sel], normal[sel]))

    def normals(face: int, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=float)
        for centres, normal in by_face[face]:
            if len(centres) == len(points) and np.allclose(centres, points, rtol=0, atol=1e-9):
                return normal
        centres = np.concatenate([c for c, _ in by_face[face]])
        normal = np.concatenate([n for _, n in by_face[face]])
        idx, _ = nearest(points, centres, chunk=max(1, 2 ** 22 // max(len(centres), 1)))
        return normal[idx]

    return normals


def rule_notes(mesh: ShellMesh, manifest: Manifest, info: dict) -> tuple[list[str], dict]:
    """What netgen could not keep of the plan and the class rules, said plainly, with its figures."""
    notes, stats = [], {}
    planned, done = info["structured_planned"], info["structured_done"]
    skipped = {int(k): v for k, v in info["structured_skipped"].items()}
    stats["structured_planned"] = len(planned)
    stats["faces_structured"] = len(done)
    left = len(planned) - len(done)
    if left:
        why = f" ({', '.join(f'face {f}: {w}' for f, w in sorted(skipped.items())[:5])})" if skipped else ""
        notes.append(f"netgen has no structured (transfinite) meshing: {left} of the {len(planned)} faces the "
                     f"plan structures are meshed free by netgen, with the plan's divisions on their edges{why}")
    webs = division_check(mesh, manifest)
    stats["web_rule_checked_edges"] = webs["checked_edges"]
    stats["web_rule_violations"] = webs["violations"]
    if webs["violations"]:
        notes.append(f"web rule not kept: {webs['violations']} of {webs['checked_edges']} edges with fixed "
                     f"divisions (1 element across each web strip) are not that many elements "
                     f"(edges {webs['violating_edges'][:10]})")
    strips = strips_one_across(mesh, manifest)
    stats["web_strips_checked"] = strips["strips"]
    stats["web_strips_one_across"] = strips["one_across"]
    stats["web_strips_not_one_across"] = strips["strips"] - strips["one_across"]
    if strips["not_one_across"]:
        notes.append(f"web strips not one element across: {strips['strips'] - strips['one_across']} of "
                     f"{strips['strips']} have nodes inside (faces {strips['not_one_across'][:10]}); see "
                     f"scores.web_cross_sections for the elements across each web")
    return notes, stats
