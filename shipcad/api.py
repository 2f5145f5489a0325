"""The Python API: the same functions the CLI calls, one per stage.

    model, warnings = load("deck.json")       # dictionary -> validated model
    repaired = repair(model)                  # model -> clean BREP + manifest + report
    write_repair(repaired, "out/")            # geometry.brep, geometry.step, manifest.json, repair-report.json
    repaired, stage = run_file("deck.json", "out/", settings=MeshSettings(size=100))   # both stages

Every function that writes a folder checks all its arguments before any work, holds
the folder's lock, builds its files aside and swaps them in whole (`OutputFolder`):
an error or an interruption leaves the earlier results as they were.
"""
from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InputError
from .model import Model
from .outputs import InBackground, OutputFolder, write_repaired_brep, write_json, write_manifest, write_text, writing
from .readers import read

if TYPE_CHECKING:
    from mesher.timeline import Timeline

    from .meshing import MeshSettings
    from .repair import Repaired
from .validate import advice, check, validate

REPAIR_OUTPUTS = ("geometry.brep", "geometry.step", "manifest.json", "repair-report.json")

def repair(model: Model, progress=None, timeline: "Timeline | None" = None,
           defer_shape_checks: bool = False, kernel_loaded=None, on_shape=None, prepared=None) -> "Repaired":
    """Model -> clean BREP + manifest + report (`shipcad.repair.repair`). The geometry
    kernel is imported here, on first use, so that a command refused before any work
    (bad input, an absurd size) answers at once without loading it. `timeline`: where
    the spans of loading the kernel, the repair and its steps go. `defer_shape_checks`:
    the report's short edges, sharp corners and extremes are left to
    `repair.complete_shape_checks` (the caller calls it before writing the report).
    `kernel_loaded`: a `repair_process.KernelLoad`, the kernel's loading done ahead by
    this process (its span and cost are the report's `repair.load`). `on_shape(shape)`:
    called with the repaired shape as soon as it is made, before its manifest
    (`repair.pipeline.repair`). `prepared`: the kernel-free steps done already
    (`repair.prepare.prepare`, by the process `prepared.process` names), whose costs
    the report lists under that process."""
    from mesher.resources import measured
    from mesher.timeline import StepRecorder, Timeline

    timeline = timeline or Timeline()
    costs: dict = {}
    if kernel_loaded is None:
        with measured("repair.load", costs), timeline.span("repair.load"):
            from .repair import repair as repair_model
    else:
        from .repair import repair as repair_model

        timeline.add("repair.load", kernel_loaded.start, kernel_loaded.end, kernel_loaded.cpu)
        costs["repair.load"] = dict(kernel_loaded.cost)
    steps = StepRecorder(timeline, "repair", progress)  # the repair's own steps (snap, fuse, ...) as spans
    with measured("repair", costs), timeline.span("repair"):
        try:
            repaired = repair_model(model, progress=steps, defer_shape_checks=defer_shape_checks, on_shape=on_shape,
                                    prepared=prepared)
        finally:
            steps.finish()
    resources = {**costs, **repaired.report.get("resources", {})}  # + the repair's own steps
    elsewhere = set(prepared.costs) if prepared is not None and prepared.process else set()
    repaired.report["resources"] = {
        name: {**value, "process": prepared.process if name in elsewhere else timeline.process}
        for name, value in resources.items()}
    return repaired


def load(path: str | Path, tolerance: float | None = None, max_elements: int | None = None) -> tuple[Model, list[str]]:
    """Read and validate an input file; returns the model and the validation warnings.
    With `max_elements`, a mesh target size that would make more elements is refused."""
    model, warnings = load_checked(path, tolerance, max_elements)
    return model, warnings + advice(model)


def load_checked(path: str | Path, tolerance: float | None = None,
                 max_elements: int | None = None) -> tuple[Model, list[str]]:
    """`load` but for the advice (`validate.advice`, warnings only, the caller's to add):
    every refusal, and the warnings met on the way (`validate.check`)."""
    model = read(path)
    if tolerance is not None:
        model = model.with_tolerance(tolerance)
    warnings = check(model)
    if max_elements is not None and model.hints.target_size is not None:
        check_model_budget(model, model.hints.target_size, max_elements, "mesh.target_size")
    return model, warnings


def model_area(model: Model) -> float:
    """Plate area of the dictionary, mm2 (openings not taken off: the estimate errs high)."""
    from .geom import corners_array, polygon_area

    return float(sum(polygon_area(corners_array(model, p)) for p in model.plates.values()))


def check_model_budget(model: Model, size: float, max_elements: int | None, what: str) -> None:
    from mesher.budget import elements_for_area, over_budget

    estimate = elements_for_area(model_area(model), size)
    if over_budget(estimate, max_elements):
        raise InputError(f"{what} {size:g} mm would make about {estimate:,} elements, more than "
                         f"--max-elements {max_elements:,}; use a larger size (or raise --max-elements)",
                         model.name)


def write_repair(repaired: Repaired, folder: str | Path, force: bool = False, extra_warnings=()) -> Path:
    """The repair's four files into `folder` (results of an earlier mesh there are
    stale once the geometry changes: they are replaced too, so need `force`)."""
    from .meshing import mesh_outputs

    with OutputFolder(folder, REPAIR_OUTPUTS, force, replaces=mesh_outputs()) as out:
        write_repair_files(repaired, out.path, extra_warnings)
    return Path(folder)


def write_repair_files(repaired: Repaired, folder: Path, extra_warnings=(), progress=None,
                       timeline: "Timeline | None" = None, release: bool = False, on_manifest=None,
                       written=None) -> None:
    """The four files straight into `folder` (a staging folder the caller owns); the
    report, written last, holds what writing each of the others cost (`resources`);
    `progress` counts the files; `timeline` gets a span per file; `release`: the shape
    and the manifest are let go as soon as the files have what they need of them, and
    `on_manifest(manifest)` is called before (`write_repair_rest`); `written`: see
    `write_brep_file`."""
    from mesher.progress import counted

    tick = counted(progress, "write geometry", REPAIR_OUTPUTS, "files")
    tick(0)
    write_brep_file(repaired, folder, timeline, written)
    write_repair_rest(repaired, folder, extra_warnings, lambda i: tick(i + 1), timeline, release=release,
                      on_manifest=on_manifest)


def write_brep_file(repaired: Repaired, folder: Path, timeline: "Timeline | None" = None,
                    written: "BrepWritten | None" = None) -> None:
    """geometry.brep, and its digest in the manifest when the repair found the shape
    valid (so that the mesher need not check it again). `written`: where the file was
    written already, during the repair (`BrepWritten`): not written again if it holds
    this very shape, and what writing it cost goes in the report."""
    from mesher.resources import measured
    from mesher.timeline import Timeline

    timeline = timeline or Timeline()
    costs = repaired.report.setdefault("resources", {})
    path = folder / "geometry.brep"
    if written is not None and written.holds(repaired.shape, path):
        costs["write.geometry.brep"] = dict(written.cost)
    else:
        from mesher.timeline import clock, process_cpu

        start, cpu, child_cpu = clock(), process_cpu(), 0.0
        try:
            with writing("geometry.brep"), measured("write.geometry.brep", costs):
                child_cpu = write_repaired_brep(path, repaired.shape)
        finally:  # the writing child's CPU counted too, as where the file is written during the repair
            timeline.add("write.geometry.brep", start, clock(), process_cpu() - cpu + child_cpu)
    if repaired.report.get("valid"):  # the repair checked the shape (BRepCheck_Analyzer): the mesher need not
        with writing("geometry.brep"):
            repaired.manifest.valid_brep_sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
    costs["write.geometry.brep"]["process"] = timeline.process


class BrepWritten:
    """geometry.brep written as soon as the repaired shape is known (`repair(on_shape=)`,
    inside the description, before the manifest is made), then `then()` (`shipcad run`'s
    repair child tells the command, whose meshing process starts reading the file while
    the repair describes it). The file is written by a forked child
    (`outputs.start_repaired_brep`) while the description goes on, and `then` is called
    from a thread once it is in place (the 30 x 30 grid's description waited 3.3 s for
    it, on the path to the mesh, one core idle). A shape made anew (a fuse repeated) is
    written again once the first is written, and `then` is called once only.
    `write_brep_file(written=)` leaves the file as it is if it holds the repaired shape;
    `wait()` raises here what went wrong in the writing or in `then`; `abandon()` ends a
    writing still going on (the caller failing)."""

    def __init__(self, folder: Path, timeline: "Timeline", then=None):
        self.path, self.timeline, self.then = folder / "geometry.brep", timeline, then
        self.shape = None
        self.cost: dict = {}
        self._writing = None
        self._waiter: threading.Thread | None = None
        self._failed: BaseException | None = None

    def __call__(self, shape) -> None:
        import time

        from mesher.resources import snapshot
        from mesher.timeline import clock

        from .outputs import start_repaired_brep

        self.wait()  # an earlier shape's file, in place first
        self.shape = None
        start, started = clock(), time.perf_counter()
        with writing("geometry.brep"):
            self._writing = start_repaired_brep(self.path, shape)

        def when_written() -> None:
            try:
                with writing("geometry.brep"):
                    cpu = self._writing.wait()
                if self.timeline is not None:
                    self.timeline.add("write.geometry.brep", start, clock(), cpu)  # the writing child's CPU
                self.shape, self.cost = shape, snapshot(time.perf_counter() - started)
                then, self.then = self.then, None
                if then is not None:
                    then()
            except BaseException as exc:  # noqa: BLE001 - raised in the caller's thread (`wait`)
                self._failed = exc

        self._waiter = threading.Thread(target=when_written, name="geometry.brep", daemon=True)
        self._waiter.start()

    def wait(self) -> None:
        """The last shape given is in the file (and `then` called); raises what failed."""
        if self._waiter is not None:
            self._waiter.join()
            self._waiter = None
        if self._failed is not None:
            failed, self._failed = self._failed, None
            raise failed

    def abandon(self) -> None:
        """End a writing still going on and wait for it, raising nothing."""
        if self._writing is not None:
            self._writing.kill()
        if self._waiter is not None:
            self._waiter.join()
            self._waiter = None
        self._failed = None

    def holds(self, shape, path: Path) -> bool:
        self.wait()
        return self.shape is not None and self.shape is shape and Path(path) == self.path


def write_repair_rest(repaired: Repaired, folder: Path, extra_warnings=(), tick=None,
                      timeline: "Timeline | None" = None, in_thread: bool = False, release: bool = False,
                      on_manifest=None) -> None:
    """geometry.step, manifest.json (which lists the STEP's faces) and repair-report.json,
    after `write_brep_file`: the STEP's document first (`cad_export.prepare_step`, which
    knows the file's faces), manifest.json, then the STEP file itself. `release`: the
    shape and the manifest are let go (None in `repaired`) before the STEP's transfer,
    which holds most memory (for a caller that is done with them: the 30 x 30 grid's
    manifest is 110 MB). `on_manifest(manifest)`: called once manifest.json is written
    with its manifest (the repair child sends it to `run`'s process, which meshes with it
    rather than read the file). `tick(i)` when file i of the three is done; `in_thread`:
    the costs and spans count this thread's CPU time, not the process's."""
    import time

    from mesher.timeline import Timeline

    from .cad_export import prepare_step
    from mesher.resources import collector_paused
    from .repair.stage_costs import StageCosts

    timeline = timeline or Timeline()
    tick = tick or (lambda i: None)
    span = timeline.thread_span if in_thread else timeline.span
    with StageCosts(prefix="write.", clock=time.thread_time if in_thread else time.process_time) as steps:
        with writing("geometry.step"), steps.stage("geometry.step"), span("write.geometry.step"):
            step = prepare_step(repaired.shape, repaired.manifest, repaired.manifest.tolerance)
        repaired.manifest.step = step.step_faces("geometry.step")
        with writing("manifest.json"), steps.stage("manifest.json"), span("write.manifest.json"), collector_paused():
            write_manifest(folder / "manifest.json", repaired.manifest)  # dicts of what exists: no cycles
        tick(1)
        if on_manifest is not None:
            on_manifest(repaired.manifest)
        if release:
            repaired.shape = repaired.manifest = None
        with writing("geometry.step"), steps.stage("geometry.step"), span("write.geometry.step"):
            step.write(folder / "geometry.step")
        del step
        tick(2)
    costs = repaired.report.setdefault("resources", {})
    for name, cost in steps.costs.items():
        costs[name] = {**cost, "process": timeline.process}
    report = dict(repaired.report)
    report["warnings"] = list(extra_warnings) + report["warnings"]
    with writing("repair-report.json"), span("write.repair-report.json"):
        write_json(folder / "repair-report.json", report)
    tick(3)


def repair_file(path: str | Path, folder: str | Path, tolerance: float | None = None, force: bool = False,
                progress=None) -> Repaired:
    """Input file -> repaired folder. The input is read and checked, and the folder
    locked and checked, before the repair starts."""
    from .meshing import mesh_outputs

    model, warnings = load(path, tolerance)
    with OutputFolder(folder, REPAIR_OUTPUTS, force, replaces=mesh_outputs()) as out:
        repaired = repair(model, progress=progress)
        repaired.report["warnings"] = warnings + repaired.report["warnings"]
        write_repair_files(repaired, out.path, progress=progress)
    return repaired


@dataclass(frozen=True)
class RunOptions:
    """What `run` is asked for beside the input and the folder: the same typed options
    for `shipcad run` and every model of a batch (which hands them to its workers as JSON)."""

    tolerance: float | None = None
    mesh: MeshSettings = field(default_factory=lambda: _mesh_settings())
    force: bool = False

    def check(self) -> "RunOptions":
        import math

        if self.tolerance is not None and not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise InputError(f"--tolerance {self.tolerance!r} must be a positive number of mm", "run")
        self.mesh.check()
        return self

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> "RunOptions":
        data = json.loads(text)
        return RunOptions(tolerance=data["tolerance"], mesh=_mesh_settings(**data["mesh"]), force=data["force"])


def _mesh_settings(**values) -> "MeshSettings":
    """`shipcad.meshing.MeshSettings` (the mesher's modules load with it, not with this one)."""
    from .meshing import MeshSettings

    return MeshSettings(**values)


def run_model(path: str | Path, folder: str | Path, options: RunOptions | None = None, progress=None,
              freeze_heap: bool = False, timeline: "Timeline | None" = None):
    """`run_file` with `RunOptions`: what `shipcad run` and the batch worker call."""
    options = (options or RunOptions()).check()
    return run_file(path, folder, options.tolerance, options.mesh, options.force, progress, freeze_heap, timeline)


def run_file(path: str | Path, folder: str | Path, tolerance: float | None = None, settings=None,
             force: bool = False, progress=None, freeze_heap: bool = False, timeline: "Timeline | None" = None):
    """Input file -> repaired and meshed folder; returns (Repaired, MeshStage). Of the
    repair only the report and the model are sure to be there: the shape and the
    manifest may have been let go once written (they are in the folder's files).
    `settings` is a `shipcad.meshing.MeshSettings` (default: its defaults). `freeze_heap`:
    a process that ends after this call keeps the repaired model out of the garbage
    collector's scans while it meshes, scores and exports (`mesher.resources.freeze_long_lived`).
    `timeline`: where every step's span goes (report.json's `timeline`; default: from now)."""
    from mesher.isolated import start_worker
    from mesher.timeline import Timeline

    from .meshing import mesh_outputs, mesh_stage

    timeline = timeline or Timeline()
    settings = (settings or _mesh_settings()).check()
    with timeline.span("read"):
        model, warnings = load_checked(path, tolerance, max_elements=settings.max_elements)
    if settings.size is not None:
        check_model_budget(model, settings.size, settings.max_elements, "--size")
    with OutputFolder(folder, REPAIR_OUTPUTS + mesh_outputs(), force) as out:
        overlap = settings.jobs_at_once() > 1
        from .repair_process import can_repair_apart, repair_and_write

        if overlap and can_repair_apart():
            return _repair_apart_meshing_meanwhile(model, warnings, out.path, settings, progress, freeze_heap,
                                                   timeline)
        with timeline.span("read.advice"):
            warnings = warnings + advice(model)
        if not overlap:
            if progress:
                progress(f"repairing {model.name}: {len(model.plates)} plates, {len(model.rods)} rods")
            repaired = repair_and_write(model, out.path, warnings, progress, timeline)  # in a child that ends here
            if progress:
                progress("meshing")
            stage = mesh_stage(out.path, out.path, settings, progress=progress, repair_report=repaired.report,
                               check_folder=False, freeze_heap=freeze_heap, timeline=timeline,
                               manifest=repaired.manifest)
            return repaired, stage
        worker = start_worker(settings.backend)  # loads gmsh while we repair
        rest = None
        try:
            if progress:
                progress(f"repairing {model.name}: {len(model.plates)} plates, {len(model.rods)} rods")
            repaired = repair(model, progress=progress, timeline=timeline)
            repaired.report["warnings"] = warnings + repaired.report["warnings"]
            rest, for_mesher = write_repair_files_meshing_first(repaired, out.path, progress, timeline, freeze_heap)
            if progress:
                progress("meshing")
            worker.after_job = rest.start  # the rest is written while the worker meshes
            stage = mesh_stage(out.path, out.path, settings, progress=progress, repair_report=repaired.report,
                               check_folder=False, freeze_heap=False, timeline=timeline,
                               manifest=for_mesher, worker=worker, before_writing=rest.wait)
        finally:
            worker.close()
            if rest is not None:
                rest.wait(quietly=True)  # never leave it writing into a staging folder being removed
    return repaired, stage


def _repair_apart_meshing_meanwhile(model: Model, warnings: list[str], folder: Path, settings, progress,
                                    freeze_heap: bool, timeline: "Timeline"):
    """`run_file`'s way with two jobs or more: the repair in a child
    (`repair_process.start_repair`; the command's process never loads OCP, 300 MB, nor
    holds the fuse's memory while it meshes) that hands the mesher its manifest once
    geometry.brep is written, then writes the STEP, manifest.json and repair-report.json
    while the meshing process, started before the repair, meshes (30 x 30 grid: the
    STEP's 36 s off the path to the mesh); the mesh's files wait for the child's. Where
    the child cannot be forked (`can_repair_apart`), `run_file` repairs in its own
    process and writes the STEP in a thread meanwhile (`write_repair_files_meshing_first`).
    `warnings`: the validation's (`load_checked`); its advice (`validate.advice`) is
    worked out while the child repairs, which puts it after them in its report."""
    from mesher.isolated import start_worker
    from mesher.progress import counted

    from .meshing import mesh_stage
    from .repair_process import prepared_ahead, start_repair

    # a small model is prepared while the child forked ahead loads the kernel, before the meshing
    # process starts: the two then share the second core one after the other, not all three at once
    if progress:
        progress(f"repairing {model.name}: {len(model.plates)} plates, {len(model.rods)} rods")
    prepared = prepared_ahead(model, progress, timeline)
    worker = start_worker(settings.backend)  # loads gmsh while the child repairs
    flight = None
    try:
        # the child must not hold the worker's stdin: the worker reads its job to the end
        from mesher.stage import load_ahead

        def advised() -> list[str]:
            with timeline.span("read.advice"):
                return advice(model)

        flight = start_repair(model, folder, warnings, progress, timeline, hand_over=True, prepared=prepared,
                              close_in_child=(worker.process.stdin.fileno(), worker.receiver.fileno()),
                              meanwhile=lambda: load_ahead(settings.backend), more_warnings=advised,
                              on_brep=lambda said: worker.read_ahead(folder / "geometry.brep", settings.memory_limit_mb,
                                                                     said.get("tolerance")))
        if progress:
            progress("meshing")
        if flight.handed_over:  # it writes the STEP while the mesher meshes: one face group fewer at once meanwhile
            from mesher.resources import BusyBeside

            worker.busy_beside = BusyBeside(flight.pid or None)
        repair_report: dict = {}

        def repair_files_written() -> None:
            repair_report.update(flight.finish().report)
            counted(progress, "write geometry", REPAIR_OUTPUTS, "files")(len(REPAIR_OUTPUTS))

        stage = mesh_stage(folder, folder, settings, progress=progress, repair_report=repair_report,
                           check_folder=False, freeze_heap=freeze_heap, timeline=timeline,
                           manifest=flight.manifest, worker=worker, before_writing=repair_files_written)
        return flight.finish(), stage
    except BaseException:
        if flight is not None:
            flight.abandon()  # never leave it writing into a staging folder being removed
        raise
    finally:
        worker.close()


class FilesAside:
    """`work()` (the repair's files after geometry.brep) in a thread, started by `start`
    once the meshing process has its job, so that it runs while the worker meshes; a
    process that ends after the command (`freeze_heap`) first puts its heap aside for the
    garbage collector there too (`mesher.resources.freeze_long_lived`), off the path
    to the mesh. `wait()`: the files are written (at once, here, if `start` never ran);
    `wait(quietly=True)`: for a caller already failing, only joins a running thread."""

    def __init__(self, work, freeze_heap: bool, timeline, done=None):
        self.work, self.freeze_heap, self.timeline, self.done = work, freeze_heap, timeline, done
        self.thread: InBackground | None = None

    def start(self) -> None:
        if self.thread is not None:
            return
        if self.freeze_heap:
            from mesher.resources import freeze_long_lived, return_free_memory

            with self.timeline.span("mesh.freeze_heap"):
                freeze_long_lived()
                return_free_memory()
        self.thread = InBackground(self.work, "write geometry.step")

    def wait(self, quietly: bool = False) -> None:
        """`done()` (in this thread: the progress display's) once the files are written."""
        if self.thread is None:
            if quietly:
                return
            self.start()
        self.thread.wait(quietly)
        if not quietly and self.done is not None:
            self.done()


def write_repair_files_meshing_first(repaired: Repaired, folder: Path, progress, timeline, freeze_heap: bool = False):
    """The repair's files for `run` with two jobs or more: geometry.brep first, then the rest
    (STEP, manifest, repair report) aside (`FilesAside`: in a thread once the mesher has
    its job). Returns the `FilesAside` and the manifest the mesher is given:
    manifest.json's own content, read back, less the STEP's face list (written with the
    STEP, and of no use to a mesher)."""
    from mesher import manifest as manifest_io
    from mesher.progress import counted

    from mesher.resources import collector_paused

    tick = counted(progress, "write geometry", REPAIR_OUTPUTS, "files")
    write_brep_file(repaired, folder, timeline)
    with timeline.span("mesh.read_manifest"), collector_paused():  # dicts and entries: no cycles
        for_mesher = manifest_io.from_dict(json.loads(repaired.manifest.dumps()))

    def rest() -> None:
        from mesher.resources import return_free_memory

        # the mesher has its own manifest (`for_mesher`): the repair's and its shape go before the STEP's transfer
        write_repair_rest(repaired, folder, (), None, timeline, in_thread=True, release=True)
        return_free_memory()  # what writing the STEP took, back to the system while the mesher works

    # the bar once all four are written, drawn by the main thread
    return FilesAside(rest, freeze_heap, timeline, done=lambda: tick(len(REPAIR_OUTPUTS))), for_mesher
