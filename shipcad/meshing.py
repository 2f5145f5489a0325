"""The mesh stage as the CLI runs it: `mesher.stage` inside an `OutputFolder`, its
errors turned into shipcad's (bad input exits 2, a failed meshing 1).

    repaired folder -> mesher.stage.run_stage -> mesh.* + report.json (swapped in whole)
"""
from __future__ import annotations

import json
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from mesher import manifest as manifest_io
from mesher.backends import BadInputError, MeshingError
from mesher.mesh import ShellMesh
from mesher.stage import (
    DEFAULT_TAU_MIN,
    MESH_FORMATS,
    SettingsError,
    read_manifest,
    run_stage,
    summary_lines,
    write_stage,
)
from mesher.stage import MeshSettings as _StageSettings
from mesher.timeline import Timeline

from .errors import GeometryError, InputError
from .outputs import OutputFolder, writing

__all__ = ["DEFAULT_TAU_MIN", "MESH_FORMATS", "MeshSettings", "MeshStage", "load_report", "mesh_outputs",
           "mesh_stage", "summary_lines"]


class MeshSettings(_StageSettings):
    """`mesher.stage.MeshSettings` whose refusals are shipcad's bad input (exit 2)."""

    def check(self) -> "MeshSettings":
        try:
            return super().check()
        except SettingsError as exc:
            raise InputError(str(exc), "mesh") from None


@dataclass
class MeshStage:
    report: dict
    mesh: ShellMesh
    flagged: bool


def mesh_outputs() -> tuple[str, ...]:
    from mesher.stage import output_names

    return output_names()


def mesh_stage(repaired_folder, out_folder, settings: MeshSettings | None = None, force: bool = False,
               progress=None, repair_report: dict | None = None, check_folder: bool = True,
               freeze_heap: bool = False, timeline: Timeline | None = None, manifest=None, worker=None,
               before_writing=None) -> MeshStage:
    """Mesh a repaired folder into `out_folder`. With `check_folder` the outputs are
    built aside and swapped in whole (`OutputFolder`); without, they are written
    straight into `out_folder` (a staging folder the caller owns). `freeze_heap`: a
    process that ends after this call keeps what is alive once the manifest is read out
    of the garbage collector's scans (`mesher.resources.freeze_long_lived`) and gives
    the memory freed so far (the repair's) back to the system before the mesher starts.
    `timeline`: where the steps' spans go (report.json's `timeline`; default: from now).
    `manifest`: the folder's manifest, already read (`shipcad run` has it before its
    manifest.json is written); `worker`: the meshing process, started ahead
    (`mesher.isolated.start_worker`; the caller closes it; without one, one is started here
    when more than one process may work at once, `MeshSettings.jobs_at_once`, so that it
    loads its libraries while this process reads the manifest); `before_writing()`: called
    once the mesh is scored, before the stage's files are written (`shipcad run` waits
    there for its repair files written meanwhile, whose report report.json holds). With
    a worker, it writes mesh.bdf and mesh.inp itself while this process scores the mesh."""
    settings = (settings or MeshSettings()).check()
    if worker is None and settings.jobs_at_once() > 1:
        from mesher.isolated import start_worker

        worker = start_worker(settings.backend)
        try:
            return mesh_stage(repaired_folder, out_folder, settings, force, progress, repair_report, check_folder,
                              freeze_heap, timeline, manifest, worker, before_writing)
        finally:
            worker.close()
    timeline = timeline or Timeline()
    repaired_folder = Path(repaired_folder)
    try:
        if manifest is None:
            with timeline.span("mesh.read_manifest"):
                manifest = read_manifest(repaired_folder)
    except manifest_io.ManifestError as exc:
        raise InputError(str(exc), str(repaired_folder / "manifest.json")) from None
    try:  # the budget, before the output folder is touched
        settings.check_budget(_estimate(manifest, settings))
    except SettingsError as exc:
        raise InputError(str(exc), str(repaired_folder)) from None
    if freeze_heap:
        from mesher.resources import freeze_long_lived, return_free_memory

        with timeline.span("mesh.freeze_heap"):
            freeze_long_lived()
            return_free_memory()
    meshing = MeshingJob(settings, progress, timeline, worker, before_writing)
    if not check_folder:
        return _mesh_into(repaired_folder, manifest, Path(out_folder), meshing, repair_report)
    with OutputFolder(out_folder, mesh_outputs(), force) as out:
        return _mesh_into(repaired_folder, manifest, out.path, meshing, repair_report)


@dataclass
class MeshingJob:
    """How `mesh_stage` meshes: its settings, progress, timeline, meshing process started
    ahead (or None) and what to wait for before writing (or None)."""

    settings: MeshSettings
    progress: object
    timeline: Timeline
    worker: object = None
    before_writing: object = None


def _estimate(manifest, settings) -> int:
    from mesher.budget import estimate_elements

    return estimate_elements(manifest, settings.size)


def _mesh_into(repaired_folder: Path, manifest, out_folder: Path, job: MeshingJob,
               repair_report: dict | None) -> MeshStage:
    settings, progress = job.settings, job.progress
    try:
        result = run_stage(repaired_folder, settings, progress=progress, manifest=manifest, timeline=job.timeline,
                           worker=job.worker, export_to=out_folder)
    except (BadInputError, manifest_io.ManifestError) as exc:  # the folder's files, not the mesher, are at fault
        raise InputError(str(exc), str(repaired_folder)) from None
    except MeshingError as exc:
        raise GeometryError(f"{manifest.model}: meshing failed ({settings.backend}): {exc}") from None
    if job.before_writing is not None:
        job.before_writing()
    resources = stage_resources(result)
    extra = {"resources": resources}
    if repair_report is not None:
        extra["repair"] = repair_report
    report = write_stage(result, out_folder, extra=extra, wrap=lambda name: _measured_writing(name, resources),
                         progress=progress)
    return MeshStage(report, result.mesh, result.flagged)


def stage_resources(result) -> dict:
    """Seconds and memory per stage so far: the meshing child's loading, check and
    meshing (`mesher.worker`), then scoring in this process (its peak so far)."""
    from mesher.resources import snapshot

    worker = result.report.get("backend_stats", {}).get("worker") or {}
    out = {f"mesh.{step}": {**worker[step], "process": "mesher.worker"}
           for step in ("load", "check", "mesh") if step in worker}
    if worker:
        out["mesh.check"]["validity"] = worker.get("validity")
        out["mesh.check"]["read_ahead"] = worker.get("read_ahead")  # the BREP read before the manifest came
    for stage in ("score", "fullquad"):
        if stage in result.timings:
            out[stage] = {**snapshot(result.timings[stage]), "process": "shipcad"}
    return out


@contextmanager
def _measured_writing(name: str, resources: dict):
    """`writing(name)` that also records each mesh file's cost in `resources`; the
    report is written last, so it holds every mesh file's entry."""
    from mesher.resources import measured

    with writing(name):
        if name.startswith("mesh"):
            with measured(f"export.{name}", resources):
                yield
            resources[f"export.{name}"]["process"] = "shipcad"
        else:
            yield


def load_report(folder) -> dict:
    return json.loads((Path(folder) / "report.json").read_text())
