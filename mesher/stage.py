"""The mesh stage: a repaired folder (BREP + manifest) -> mesh, scores, report.

    result = run_stage(folder, MeshSettings(size=100))     # mesh, score, full-quad fallback
    write_stage(result, out_folder)                        # mesh.*, mesh-fullquad.*, report.json

When tau falls below `tau_min` (the paper's quality flag), or the web rule is broken
(whichever engine meshed), the full-quad mesh is built as well and written beside the
first as mesh-fullquad.*; the caller exits with 3. The web rule is what a surveyor
counts: `elements_across_web` elements along every sampled line across a web's height
(`checks.web_cross_sections`; lines through an opening are left out), and every edge
whose divisions the manifest fixes meshed with that many elements. Any sampled line off
the rule raises the flag, also where the geometry forces it (a line through the short
cells beside a junction that cannot line up): the report and the summary name each such
web with its counts, for the surveyor to judge. Lines through the elements around an
opening (`opening_band`, the immediate band of an opening) are left out of the flag's
count, as lines through the opening itself are left out of the check's.
The files written are those of the exporters' registry (`mesher.export.WRITERS`).
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import checks, export
from . import manifest as manifest_io
from .backends import BACKENDS, DEFAULT_BACKEND, MeshingError, SettingsError
from .budget import DEFAULT_MAX_ELEMENTS, estimate_elements, over_budget
from .fullquad import full_quad
from .isolated import DEFAULT_MEMORY_LIMIT_MB, Worker
from .mesh import ShellMesh
from .progress import EngineProgress, Report, Step, counted
from .progress import report as report_progress
from .beside import Beside
from .run import mesh_folder
from .timeline import Timeline

DEFAULT_TAU_MIN = 95.0
MESH_FORMATS = tuple(export.WRITERS)
REPORT_NAME = "report.json"
REPORT_HTML = "report.html"
WORKER_FORMATS = ("bdf", "inp", "msh")
"""The mesh files the meshing process writes itself, after sending its mesh, while this
process scores it (`run_stage(export_to=...)`, with a worker started ahead): those that
need no scores; mesh.vtu (per-element quality) and report.html are written here. (30 x 30
grid: the three 8 s of CPU, scoring, mesh.vtu and report.html 14 s.)"""
WEBS_LISTED = 10
"""Webs off the rule the summary names one by one (report.json has them all, up to the check's cap)."""


class BudgetError(SettingsError):
    """The estimated element count is above the limit (bad input: a size too small)."""


@dataclass(frozen=True)
class MeshSettings:
    """What the mesh stage is asked for; `check()` refuses nonsense before any work."""

    backend: str = DEFAULT_BACKEND
    """A name in `mesher.backends.BACKENDS`, or "module:function" for a backend of one's own."""
    size: float | None = None
    """Global target element size, mm (None: the manifest's target and the size rule)."""
    tau_min: float = DEFAULT_TAU_MIN
    """Share of quads (%) below which the quality flag is raised."""
    max_elements: int | None = DEFAULT_MAX_ELEMENTS
    """Refuse to mesh when the estimated element count is above this (None: no limit)."""
    timeout: float | None = None
    """Seconds the meshing may take before its process is stopped (None: no limit)."""
    memory_limit_mb: int | None = DEFAULT_MEMORY_LIMIT_MB
    """Address space the meshing process may take (None: no cap)."""
    jobs: int | None = None
    """Processes meshing face groups at once (None: the cores available); the mesh
    is the same whatever it is."""

    def check(self) -> "MeshSettings":
        module, _, function = str(self.backend).partition(":")
        if self.backend not in BACKENDS and not (module and function):  # a registered name, or module:function
            raise SettingsError(f"--backend {self.backend!r} is not one of {', '.join(sorted(BACKENDS))}")
        if self.size is not None and not (isinstance(self.size, (int, float)) and math.isfinite(self.size)
                                          and self.size > 0):
            raise SettingsError(f"--size {self.size!r} must be a positive number of mm")
        if not (isinstance(self.tau_min, (int, float)) and 0 <= self.tau_min <= 100):
            raise SettingsError(f"--tau-min {self.tau_min!r} must be a share of quads between 0 and 100")
        if self.max_elements is not None and not (isinstance(self.max_elements, int) and self.max_elements > 0):
            raise SettingsError(f"--max-elements {self.max_elements!r} must be a positive whole number")
        if self.timeout is not None and not (isinstance(self.timeout, (int, float)) and math.isfinite(self.timeout)
                                             and self.timeout > 0):
            raise SettingsError(f"--mesh-timeout {self.timeout!r} must be a positive number of seconds")
        if self.memory_limit_mb is not None and not (isinstance(self.memory_limit_mb, int)
                                                     and self.memory_limit_mb > 0):
            raise SettingsError(f"--memory-limit {self.memory_limit_mb!r} must be a positive whole number of MB")
        if self.jobs is not None and not (isinstance(self.jobs, int) and not isinstance(self.jobs, bool)
                                          and self.jobs > 0):
            raise SettingsError(f"--jobs {self.jobs!r} must be a positive whole number")
        return self

    def jobs_at_once(self) -> int:
        """`jobs`, or the cores this process may run on."""
        if self.jobs:
            return self.jobs
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except (AttributeError, OSError):
            return max(1, os.cpu_count() or 1)

    def check_budget(self, estimate: int) -> None:
        if over_budget(estimate, self.max_elements):
            size = f"--size {self.size:g} mm" if self.size else "the target size"
            raise BudgetError(f"{size} would make about {estimate:,} elements, more than --max-elements "
                              f"{self.max_elements:,}; use a larger size (or raise --max-elements)")


@dataclass
class StageResult:
    mesh: ShellMesh
    report: dict
    flagged: bool
    fullquad: ShellMesh | None = None
    timings: dict = field(default_factory=dict)
    manifest: manifest_io.Manifest | None = None
    """The manifest meshed (report.html places the plates and the repair's fixes by it)."""
    source: Path | None = None
    """The repaired folder meshed (report.html reads its repair-report.json)."""
    timeline: Timeline = field(default_factory=Timeline)
    """When each step ran, in every process (report.json's `timeline`)."""
    written_by_worker: tuple = ()
    """The mesh formats the meshing process is writing into the output folder (`WORKER_FORMATS`)."""
    worker: Worker | None = None
    """That process, to wait for (`Worker.exported`)."""
    quality: dict | None = None
    """`mesher.report.html.shell_quality` of `mesh`, from the measures scoring computed
    (for mesh.vtu and report.html; None: computed when they are written)."""


def output_names() -> tuple[str, ...]:
    """Every file the stage may write (the full-quad set only when flagged)."""
    return (tuple(f"mesh.{ext}" for ext in MESH_FORMATS) + (REPORT_NAME, REPORT_HTML)
            + tuple(f"mesh-fullquad.{ext}" for ext in MESH_FORMATS))


def read_manifest(folder: Path) -> manifest_io.Manifest:
    """The manifest of a repaired folder (`ManifestError` names what is wrong)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise manifest_io.ManifestError(f"{folder}: is not a repaired folder (run `shipcad repair` first)")
    if not (folder / "manifest.json").exists():
        raise manifest_io.ManifestError(f"{folder}: holds no manifest.json (run `shipcad repair` first)")
    return manifest_io.read(folder / "manifest.json")


SCORE_PARTS = ("quality", "conformity", "per plate", "web checks and worst elements")
"""What `score` computes, in order: the parts its progress counts (the last one's end
is reported by the caller, `score_counted`)."""


def score(mesh: ShellMesh, manifest: manifest_io.Manifest, progress: Report | None = None,
          stage: str = "score", em: dict | None = None) -> dict:
    """Quality, class rules, conformity and the manifest's rules (`checks`) of one mesh.
    `em`: `metrics.quality.element_metrics` of its shells (computed here when None), the
    per-element measures that the summary, the per-plate table and the worst elements share."""
    from metrics import check_conformity, to_jsonable
    from metrics.quality import element_metrics, summarize

    tick = counted(progress, stage, SCORE_PARTS)
    tick(0)
    if em is None:
        em = element_metrics(mesh.nodes, mesh.quads, mesh.trias)
    quality = summarize(em)
    tick(1)
    conformity = check_conformity(mesh.nodes, mesh.quads, mesh.trias, mesh.beams)
    tick(2)
    per_plate = _per_group_name(mesh, em)
    tick(3)
    divisions = checks.divisions(mesh, manifest)
    by_web = None
    if mesh.quad_face is not None and mesh.tria_face is not None:
        by_web = checks.elements_by_web(mesh, checks.web_strip_faces(manifest))
    band = opening_band(mesh, manifest, by_web)
    every, outside = checks.web_cross_sections_for(mesh, manifest, [None, band], by_web=by_web)
    webs = sorted({f.web.web for f in manifest.faces if f.role == "web_strip" and f.web is not None})
    return {
        "quality": to_jsonable(quality),
        "conformity": {k: to_jsonable(v) for k, v in conformity.items() if not k.endswith(("_array", "_ids", "_pairs"))},
        "webs": {"webs": len(webs), **divisions},
        "web_cross_sections": every,
        "web_cross_sections_outside_openings": outside,
        "triangles_on_webs": checks.triangles_on_webs(mesh, manifest),
        "web_triangles": checks.web_triangles(mesh, manifest, band),
        "response_points": checks.response_points(mesh, manifest),
        "worst_elements": _worst_elements(mesh, em=em),
        "per_group": {k: to_jsonable(v) for k, v in per_plate.items()},
    }


def _per_group_name(mesh: ShellMesh, em: dict) -> dict:
    """`metrics.per_group` of the shells by their groups' names, the names sorted (groups of
    one name taken together), each element labelled by its name's rank rather than by the
    name itself: numpy orders 630,000 ints, not 630,000 Python strings (30 x 30 grid)."""
    from metrics import per_group

    names = sorted({g.name for g in mesh.groups})
    rank = {name: k for k, name in enumerate(names)}
    code = np.array([rank[g.name] for g in mesh.groups] or [0], dtype=np.int64)
    by_rank = per_group(mesh.nodes, mesh.quads, mesh.trias, code[np.asarray(mesh.quad_group, dtype=np.int64)],
                        code[np.asarray(mesh.tria_group, dtype=np.int64)], em=em)
    return {names[k]: summary for k, summary in by_rank.items()}


def score_counted(mesh: ShellMesh, manifest: manifest_io.Manifest, progress: Report | None,
                  stage: str = "score", em: dict | None = None) -> dict:
    """`score`, its progress reported to its end."""
    scores = score(mesh, manifest, progress, stage, em)
    counted(progress, stage, SCORE_PARTS)(len(SCORE_PARTS))
    return scores


_NONE = np.zeros(0, dtype=np.int64)


def opening_band(mesh: ShellMesh, manifest: manifest_io.Manifest,
                 by_web: tuple[dict, dict] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(quads, trias) masks of the web elements with a node on an opening of their web:
    the edges of a web's elements that only one of them has form loops, the outline
    (the loop of the largest extent) and one loop round each opening. `by_web`:
    `checks.elements_by_web` of the mesh, when known."""
    quad_mask = np.zeros(len(mesh.quads), dtype=bool)
    tria_mask = np.zeros(len(mesh.trias), dtype=bool)
    if mesh.quad_face is None or mesh.tria_face is None:
        return quad_mask, tria_mask
    webs: dict[int, list] = {}
    for f in manifest.faces:
        if f.role == "web_strip" and f.web is not None:
            webs.setdefault(f.web.web, []).append(f)
    # the elements of every web found in one pass (a search of the whole mesh per web
    # grows with webs x elements)
    quads_of, trias_of = by_web if by_web is not None else checks.elements_by_web(mesh, webs)
    n = max(len(mesh.nodes), 1)  # the edge keys' base
    for web_id in sorted(webs):
        quad_ids, tria_ids = quads_of.get(web_id, _NONE), trias_of.get(web_id, _NONE)
        cells = [mesh.quads[quad_ids], mesh.trias[tria_ids]]
        pairs = np.concatenate([np.sort(np.stack([c, np.roll(c, -1, axis=1)], 2).reshape(-1, 2), axis=1)
                                for c in cells if len(c)] or [np.zeros((0, 2), dtype=np.int64)])
        # the edges only one of the web's elements has, each (smaller node, larger node) as
        # one int64 key (np.unique over rows sorts a structured view: 6 times slower)
        keys, uses = np.unique(pairs[:, 0].astype(np.int64) * n + pairs[:, 1], return_counts=True)
        once = keys[uses == 1]
        loops = _loops(np.column_stack([once // n, once % n]))
        if len(loops) < 2:
            continue
        extent = [float(np.linalg.norm(np.ptp(mesh.nodes[nodes], axis=0))) for nodes in loops]
        outline = int(np.argmax(extent))
        on_openings = np.concatenate([nodes for k, nodes in enumerate(loops) if k != outline])
        quad_mask[quad_ids[np.isin(cells[0], on_openings).any(axis=1)]] = True
        if len(cells[1]):
            tria_mask[tria_ids[np.isin(cells[1], on_openings).any(axis=1)]] = True
    return quad_mask, tria_mask


def _loops(edges: np.ndarray) -> list[np.ndarray]:
    """The node sets of the connected pieces of a set of edges (node pairs), each ascending,
    the pieces in the order of their smallest nodes. Each node points at a smaller one
    (its root, the piece's smallest node, in the end): the larger of an edge's two roots
    is hooked under the smaller, then the pointers are followed to their roots, until
    every edge's two ends have one root (in arrays: a Python union-find over the 30 x 30
    grid's web outlines took 0.3 s of the score)."""
    if not len(edges):
        return []
    nodes, ends = np.unique(np.asarray(edges, dtype=np.int64), return_inverse=True)
    a, b = ends.reshape(-1, 2).T
    root = np.arange(len(nodes))
    while True:
        ra, rb = root[a], root[b]
        apart = ra != rb
        if not apart.any():
            break
        np.minimum.at(root, np.maximum(ra, rb)[apart], np.minimum(ra, rb)[apart])
        while True:
            further = root[root]
            if np.array_equal(further, root):
                break
            root = further
    order = np.argsort(root, kind="stable")  # by root, then (stable) by node
    starts = np.flatnonzero(np.r_[True, root[order][1:] != root[order][:-1]])
    return np.split(nodes[order], starts[1:])


def _worst_elements(mesh: ShellMesh, n: int = 10, em: dict | None = None) -> dict:
    """`metrics.worst_elements` with what an analyst needs to find them: the element
    number of the exports (quads 1..Q, trias Q+1..), the plate, the BREP face."""
    from metrics import worst_elements

    worst = worst_elements(mesh.nodes, mesh.quads, mesh.trias, n, em=em)
    n_quads = len(mesh.quads)
    names = [g.name for g in mesh.groups]
    out = {}
    for ranking, items in worst.items():
        out[ranking] = []
        for e in items:
            i = e["index"]
            local = i if i < n_quads else i - n_quads
            group = mesh.quad_group if i < n_quads else mesh.tria_group
            faces = mesh.quad_face if i < n_quads else mesh.tria_face
            out[ranking].append({
                "element": i + 1, "kind": e["kind"], "group": names[int(group[local])],
                "face": int(faces[local]) if faces is not None else None,
                "centroid": [round(c, 3) for c in e["centroid"]],
                "min_angle_deg": round(e["min_angle_deg"], 3), "max_angle_deg": round(e["max_angle_deg"], 3),
                "aspect_ratio": round(e["aspect_ratio"], 3),
            })
    return out


def quality_flag(scores: dict, tau_min: float) -> dict:
    """The quality flag of a mesh's scores (`score`): raised by tau below `tau_min`, by a
    web cross-section off the rule outside the openings' bands, or by an edge whose
    fixed divisions were not kept; `reasons` says which."""
    tau = scores["quality"].get("tau") or 0.0
    web_violations = scores["webs"].get("violations") or 0
    sections = scores["web_cross_sections_outside_openings"]
    sections_off = (sections.get("cross_sections") or 0) - (sections.get("exact") or 0)
    reasons = [why for why, broken in (("tau", tau < tau_min), ("web_cross_sections", sections_off > 0),
                                       ("web_divisions", web_violations > 0)) if broken]
    flag = {"raised": bool(reasons), "reasons": reasons, "tau": tau, "tau_min": tau_min}
    if sections_off:
        flag["web_cross_sections_off_rule"] = sections_off
        flag["webs_off_rule"] = [w["web"] for w in sections.get("webs_off_rule") or []]
    if web_violations:
        flag["web_rule_violations"] = web_violations
    return flag


def load_ahead(backend: str) -> None:
    """Load what `run_stage` needs in this process before and after the meshing process
    works (the backend's option check, the scores, the report), for a caller that has
    time now: `shipcad run`, while its repair child repairs (G1: 0.2 s of imports that lay
    between the manifest's arrival and the meshing process's job, or before the scores).
    Not the mesh files' reader (meshio, `metrics.score`): this process scores the mesh it
    holds, and meshio's import was 0.14 s of CPU beside the kernel's loading."""
    import metrics.breakdown  # noqa: F401
    import metrics.conformity  # noqa: F401
    import metrics.jsonable  # noqa: F401
    import metrics.quality  # noqa: F401
    import metrics.webs  # noqa: F401

    from .backends import load_option_check
    from .report import html  # noqa: F401

    load_option_check(backend)


def run_stage(folder, settings: MeshSettings | None = None, progress=None,
              manifest: manifest_io.Manifest | None = None, timeline: Timeline | None = None,
              worker: Worker | None = None, export_to: Path | None = None) -> StageResult:
    """Mesh `folder`, score the mesh and, when flagged, build the full-quad mesh too.
    Raises `SettingsError` (bad settings, over budget), `ManifestError`, `MeshingError`.
    `timeline`: where the steps' spans go (default: a new one, from now); `worker`: the
    meshing process, started ahead (`mesher.isolated.start_worker`; its starter closes it);
    with it, `export_to`: the output folder, where it writes the `WORKER_FORMATS` files
    itself (`write_stage` waits for them)."""
    from metrics import to_jsonable

    timeline = timeline or Timeline()
    settings = (settings or MeshSettings()).check()
    folder = Path(folder)
    manifest = manifest or read_manifest(folder)
    settings.check_budget(estimate_elements(manifest, settings.size))
    timings = {}
    t = time.perf_counter()
    report_progress(progress, Step("mesher: load and check", logged=False))  # till the worker's first step
    with timeline.span("mesh"):
        result = mesh_folder(folder, backend=settings.backend, size=settings.size,
                             progress=EngineProgress(progress) if progress else None,
                             timeout=settings.timeout, memory_limit_mb=settings.memory_limit_mb, jobs=settings.jobs,
                             manifest=manifest, worker=worker,
                             export=(str(export_to), WORKER_FORMATS) if worker is not None and export_to else None)
    timings["mesh"] = time.perf_counter() - t
    timeline.extend(result.stats.pop("timeline", None))
    mesh = result.mesh
    if isinstance(manifest, manifest_io.ReceivedManifest):  # received pickled: read only now, the mesh back
        with timeline.span("read.manifest_received"):
            manifest = manifest.load()

    from metrics.quality import element_metrics

    from .report.html import shell_quality

    t = time.perf_counter()
    with timeline.span("score"):
        em = element_metrics(mesh.nodes, mesh.quads, mesh.trias)  # once, for the scores and the files
        scores = score_counted(mesh, manifest, progress, em=em)
    timings["score"] = time.perf_counter() - t
    with timeline.span("quality"):  # per element: for mesh.vtu and report.html
        quality = shell_quality(mesh, manifest, em=em)
    del em
    flag = quality_flag(scores, settings.tau_min)
    flagged, tau = flag["raised"], flag["tau"]
    fq, fullquad_scores = None, None
    if flagged:
        report_progress(progress, f"quality flag ({', '.join(flag['reasons'])}; tau {tau:.1f}, "
                                  f"--tau-min {settings.tau_min:g}): building the full-quad mesh too")
        t = time.perf_counter()
        report_progress(progress, Step("full-quad mesh"))
        with timeline.span("fullquad"):
            fq = full_quad(mesh)
            fullquad_scores = score_counted(fq, manifest, progress, "score full-quad")
        timings["fullquad"] = time.perf_counter() - t
    report = {
        "model": manifest.model,
        "backend": settings.backend,
        "sizes": result.stats.get("size_rule") or result.stats.get("sizes"),
        "counts": {"nodes": int(len(mesh.nodes)), "quads": int(len(mesh.quads)), "trias": int(len(mesh.trias)),
                   "beams": int(len(mesh.beams))},
        "scores": scores,
        "quality_flag": flag,
        "fullquad": fullquad_scores,
        "backend_stats": to_jsonable(result.stats),
        "messages": list(result.messages),
        "timings_s": {},
        "outputs": [],
        "versions": versions(),
    }
    by_worker = WORKER_FORMATS if worker is not None and export_to else ()
    return StageResult(mesh, report, flagged, fq, timings, manifest, folder, timeline, by_worker,
                       worker if by_worker else None, quality)


def write_stage(result: StageResult, folder, extra: dict | None = None, wrap=None,
                progress: Report | None = None) -> dict:
    """mesh.* (and mesh-fullquad.* when flagged) and report.json into `folder`; returns
    the report as written. `extra` goes into the report (e.g. the repair's report);
    `wrap(name)` is a context manager around each file's writing (to name the file in
    an OS error); `progress` counts the files.

    The end of a run on two cores: report.html is written while the meshing process
    still writes the files it writes (`WORKER_FORMATS`), and mesh.vtu in a thread beside
    both (its writer spends most of its time in zlib, which lets go of the GIL: 30 x 30
    grid, 1.37 of its 1.58 s); report.json, last, once every file is written. Where a mesh file
    fails, the page written meanwhile is taken back, as it would not have been written."""
    from contextlib import nullcontext

    from .export._common import atomic_open
    from .report.html import shell_quality

    wrap = wrap or (lambda name: nullcontext())
    folder = Path(folder)
    t = time.perf_counter()
    meshes = [(stem, mesh) for stem, mesh in (("mesh", result.mesh), ("mesh-fullquad", result.fullquad))
              if mesh is not None]
    names = tuple(f"{stem}.{ext}" for stem, _ in meshes for ext in MESH_FORMATS)
    tick = counted(progress, "export", names, "files")
    quality = result.quality
    if quality is None:
        with result.timeline.span("quality"):  # per element, once: for mesh.vtu and report.html
            quality = shell_quality(result.mesh, result.manifest)
    written: list[str] = []
    aside = None  # mesh.vtu, written in a thread beside the rest
    page_written = False
    try:
        for stem, mesh in meshes:
            with export.numbers_shared(mesh.nodes):  # the node coordinates' texts, for every file that prints them
                for ext in MESH_FORMATS:
                    name = f"{stem}.{ext}"
                    if stem == "mesh" and ext in result.written_by_worker:
                        continue
                    tick(len(written))
                    if (stem, ext) == ("mesh", "vtu"):
                        aside = Beside(lambda name=name, mesh=mesh: _write_mesh(mesh, folder / name, wrap(name), quality),
                                       f"export.{name}", result.timeline.spans, result.timeline.process)
                    else:
                        with result.timeline.span(f"export.{name}"):
                            _write_mesh(mesh, folder / name, wrap(name), None)  # per-element quality: mesh.vtu's alone
                    written.append(name)
        report = dict(result.report)
        report["outputs"] = list(names) + [REPORT_NAME, REPORT_HTML]  # the page does not show it: every file, or an error
        report.update(extra or {})
        with wrap(REPORT_HTML), result.timeline.thread_span(f"write.{REPORT_HTML}"):  # first: report.json has its span
            write_report_html(result, folder, report, quality)
        page_written = True
        if result.written_by_worker:
            _wait_for_worker_files(result, folder, extra, wrap)
            written += [f"mesh.{ext}" for ext in result.written_by_worker]
        if aside is not None:
            aside.result()
    except BaseException:
        if aside is not None:
            aside.wait()  # never left writing behind an error (its folder may be taken away)
        if page_written:
            (folder / REPORT_HTML).unlink(missing_ok=True)
        raise
    tick(len(written))
    timings = {**result.timings, "export": time.perf_counter() - t}
    report["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    report["timeline"] = result.timeline.as_report()
    with wrap(REPORT_NAME):
        with atomic_open(folder / REPORT_NAME) as fh:
            fh.write(json.dumps(report, indent=1, ensure_ascii=True) + "\n")
    result.report = report
    return report


def _write_mesh(mesh: ShellMesh, path: Path, wrapping, quality: dict | None) -> None:
    with wrapping:
        export.write(mesh, path, **({"quality": quality} if quality is not None else {}))


def _wait_for_worker_files(result: StageResult, folder: Path, extra: dict | None, wrap) -> None:
    """The meshing process's files (`WORKER_FORMATS`) waited for; its costs go into
    ``extra["resources"]``, its spans into the timeline, its failure raised as the file's."""
    first = f"mesh.{result.written_by_worker[0]}"
    with result.timeline.thread_span("export.wait_for_worker"):  # this thread's CPU: mesh.vtu may be written beside
        done = result.worker.exported(first)
    result.timeline.extend(done["spans"])
    if extra is not None and "resources" in extra:
        extra["resources"].update(done["costs"])
    if done["error"] is not None:
        name, fmt, reason = done["error"]
        with wrap(name):
            raise export.WriteError(folder / name, fmt, reason)


def write_report_html(result: StageResult, folder: Path, report: dict, quality: dict | None = None) -> None:
    """report.html beside report.json; the repair's report from `report["repair"]` (shipcad
    run), else the repair-report.json of the folder meshed, when there is one; `quality`:
    `mesher.report.html.shell_quality` of the mesh, when computed already."""
    from .report import write_report

    repair = report.get("repair")
    for where in (result.source, folder):
        if repair is None and where is not None and (Path(where) / "repair-report.json").is_file():
            try:
                repair = json.loads((Path(where) / "repair-report.json").read_text())
            except (OSError, ValueError):  # a damaged repair report: the page goes without it
                repair = None
    write_report(result.mesh, report, folder / REPORT_HTML, manifest=result.manifest, repair=repair, quality=quality)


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
    """A few lines a person reads: the paper's measures, the worst elements, the class rules."""
    from metrics.measures import PAPER, WORST

    q = report["scores"]["quality"]
    c = report["scores"]["conformity"]
    w = report["scores"]["webs"]
    cs = report["scores"].get("web_cross_sections") or {}
    rule_cs = report["scores"].get("web_cross_sections_outside_openings") or cs
    why = (report["scores"].get("web_triangles") or {}).get("by_reason") or {}
    why = ", ".join(f"{k.replace('_', ' ')} {n}" for k, n in why.items() if n)
    lines = [
        f"{report['model']} [{report['backend']}]: |T| {q.get('n_elements')} "
        f"({q.get('n_quads')} quads, {q.get('n_trias')} trias), {report['counts']['beams']} beams",
        "  " + "  ".join(f"{m.label} {m.format(q.get(m.key))}" for m in PAPER if m.key != "n_elements"),
        "  worst: " + ", ".join(f"{m.label} {m.format(q.get(m.key))}" for m in WORST),
        f"  hanging nodes {c.get('hanging_nodes')}, duplicate nodes {c.get('duplicate_nodes')}, "
        f"web edges off the 1-element rule {w.get('violations')}, triangles on webs "
        f"{report['scores']['triangles_on_webs']}{f' ({why})' if why else ''}, response points not nodes "
        f"{len(report['scores']['response_points']['not_nodes'])}",
    ]
    worst = report["scores"].get("worst_elements") or {}
    if worst.get("by_angle"):
        a, r = worst["by_angle"][0], worst["by_aspect"][0]
        lines.append(f"  worst element by angle: {a['kind']} {a['element']} on {a['group']} at "
                     f"{_xyz(a['centroid'])}, {a['min_angle_deg']:.1f} deg; by aspect: {r['kind']} {r['element']} "
                     f"on {r['group']} at {_xyz(r['centroid'])}, {r['aspect_ratio']:.1f}")
    if cs.get("cross_sections"):
        lines.append(f"  web cross-sections {cs['rule']} elements across: {cs['exact']} of {cs['cross_sections']} "
                     f"({100 * cs['share_exact']:.0f}%), webs {cs['rule']} across everywhere: "
                     f"{cs['webs_exact_everywhere']} of {cs['webs']}, most across {cs['max_across']}; "
                     f"outside the openings' bands {rule_cs.get('exact')} of {rule_cs.get('cross_sections')}")
    flag = report["quality_flag"]
    if flag["raised"]:
        causes = []
        if q.get("tau", 0) < flag["tau_min"]:
            causes.append(f"tau {q.get('tau'):.1f} < {flag['tau_min']:g}")
        if flag.get("web_cross_sections_off_rule"):
            causes.append(f"{flag['web_cross_sections_off_rule']} web cross-sections outside the openings' "
                          f"bands not {cs.get('rule')} elements across")
        if flag.get("web_rule_violations"):
            causes.append(f"{flag['web_rule_violations']} web edges off the 1-element rule")
        lines.append(f"  quality flag: {'; '.join(causes)}; mesh-fullquad.* written too")
        off = rule_cs.get("webs_off_rule") or [] if flag.get("web_cross_sections_off_rule") else []
        for w in off[:WEBS_LISTED]:
            lines.append(f"    web {w['web']}: {' '.join(str(c) for c in w['counts'])} elements across "
                         f"(rule {rule_cs.get('rule')})")
        more = (rule_cs.get("webs", 0) - rule_cs.get("webs_exact_everywhere", 0)) - min(len(off), WEBS_LISTED)
        more = more if off else 0
        if more > 0:
            lines.append(f"    ... and {more} more webs off the rule (report.json)")
    return lines


def _xyz(c) -> str:
    return "(" + ", ".join(f"{v:.0f}" for v in c) + ")"


__all__ = [
    "BudgetError", "DEFAULT_TAU_MIN", "MESH_FORMATS", "MeshSettings", "MeshingError", "REPORT_NAME",
    "SettingsError", "StageResult", "opening_band", "output_names", "quality_flag", "read_manifest", "run_stage", "score",
    "summary_lines", "write_stage",
]
