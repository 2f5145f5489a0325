"""The repair and its files in a process of their own.

The repair holds the geometry kernel (about 300 MB once loaded) and, at its peak, the
fuse's working memory; a process gives back neither to the system while it lives. So
`run` forks a child that repairs the model and writes the four files into the folder
the caller owns, sends back the manifest, the report and the snapped model, and exits: the command's
own process never loads OCP and stays small while the mesher's process and the scoring
after it run. Progress and errors come back through a pipe as they happen: an error is
raised again here as the same exception (the same exit code and line), a child that
dies without a word is named. Where fork is not available, or this process has
loaded the kernel already (a library caller, a test), the work runs in this process.

With two jobs or more, `run` meshes while the child writes the STEP (`start_repair`
with `hand_over=True`): the child writes geometry.brep as soon as the repaired shape is
known, before its manifest is made, and says so ("brep written": the meshing process,
started before the repair, reads the file meanwhile, `mesher.isolated.Worker.read_ahead`);
it sends the mesher's manifest once made, and the STEP, manifest.json and
repair-report.json follow while the meshing process works; a thread here takes the
child's last words as they come, so the child ends as soon as it is done rather than
when the mesh is.

`shipcad run` forks the child first of all (`prefork`), so that it loads the kernel
while the command starts; `start_repair` then sends it its job through a pipe.
"""
from __future__ import annotations

import os
import pickle
import signal
import sys
import threading
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path

from mesher import manifest as manifest_io
from mesher.resources import collector_paused, kill_child, reap_child

from .errors import GeometryError
from .model import Model


@dataclass
class RepairedApart:
    """What this process keeps of a repair done in the child: its report, the snapped
    model and the manifest (`mesher.manifest.Manifest`: the one manifest.json holds, or
    the mesher's, handed over before the STEP's face list is set, `start_repair`; this
    process meshes with it: read from the file, a 30 x 30 grid's manifest holds 100 MB
    more, the parse's garbage between its objects). The shape is in the folder's
    geometry.brep, read from there by the mesher."""

    report: dict
    model: Model
    manifest: object = None
    shape: None = None


def repair_and_write(model, folder: Path, warnings: list[str], progress=None, timeline=None):
    """`api.repair` then `api.write_repair_files` into `folder`; returns a `RepairedApart`
    (a `Repaired` where there is no fork). `timeline` (a `mesher.timeline.Timeline`) gets
    the spans of the repair and its files, the child's under the process "shipcad.repair"."""
    if not can_repair_apart():
        return _in_this_process(model, folder, warnings, progress, timeline)
    return start_repair(model, folder, warnings, progress, timeline).finish()


def can_repair_apart() -> bool:
    """Whether the repair can run in a forked child: not without fork, nor in a process that
    has loaded the kernel, which may hold OCCT's worker threads that a forked child would
    wait for forever (and keeps the kernel's memory anyway)."""
    return hasattr(os, "fork") and "OCP" not in sys.modules


@dataclass
class KernelLoad:
    """When and at what cost a child loaded the geometry kernel before its job came
    (`prefork`): the repair's `repair.load` span and cost."""

    start: float
    end: float
    cpu: float
    cost: dict


@dataclass
class _Preforked:
    pid: int
    jobs: Connection
    answers: Connection


_preforked: _Preforked | None = None


def prefork() -> None:
    """Fork the repair's child now, at a command's start, if `start_repair` may run later
    (`can_repair_apart`): it loads the geometry kernel while this process loads the
    mesher's modules, starts the meshing process, reads and checks the model, then
    waits for its job (the kernel's loading began once those were done: G1's repair now
    starts about 0.2 s sooner, the 30 x 30 grid's 0.8 s, and 3.0 s with the validation's
    advice worked out meanwhile, `start_repair(more_warnings=)`). `start_repair`
    sends it one; `drop_prefork` ends it unused (a command refused or done without it)."""
    global _preforked
    if _preforked is not None or not can_repair_apart():
        return
    job_read, job_write = os.pipe()
    answer_read, answer_write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        os.close(job_write)
        os.close(answer_read)
        _waiting_child(Connection(job_read, writable=False), Connection(answer_write, readable=False))
    os.close(job_read)
    os.close(answer_write)
    _preforked = _Preforked(pid, Connection(job_write, readable=False), Connection(answer_read, writable=False))


def drop_prefork() -> None:
    """End the forked-ahead child if no job took it (nothing once one has)."""
    global _preforked
    waiting, _preforked = _preforked, None
    if waiting is not None:
        _end(waiting)


def _take_prefork() -> "_Preforked | None":
    global _preforked
    waiting, _preforked = _preforked, None
    if waiting is not None and not can_repair_apart():  # this process loaded the kernel since: not the fork's state
        _end(waiting)
        return None
    return waiting


def _end(waiting: _Preforked) -> None:
    waiting.jobs.close()
    waiting.answers.close()
    kill_child(waiting.pid)
    reap_child(waiting.pid)


def _waiting_child(jobs: Connection, channel: Connection) -> None:
    """`prefork`'s child: load the kernel, then run the job `start_repair` sends as a
    freshly forked child would (`_child`); end quietly at once when none comes."""
    try:
        from mesher.resources import die_with_parent

        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler raises for the parent's own cleanup
        die_with_parent()
        loaded = _load_kernel()
        model, folder, warnings, with_progress, origin, hand_over, more, prepared = pickle.loads(jobs.recv_bytes())
        if not more:
            jobs.close()
    except BaseException:  # noqa: BLE001 - no job (the command ended without one), or interrupted
        os._exit(0)
    _child(model, folder, warnings, channel, with_progress, origin, hand_over, loaded,
           more_warnings=jobs if more else None, prepared=prepared)


def _load_kernel() -> KernelLoad | None:
    """The kernel and the repair's modules loaded, and what that cost; None when they
    cannot be: the job's repair then meets the error again and sends it, as a child
    forked later would."""
    import time

    from mesher.resources import snapshot
    from mesher.timeline import clock, process_cpu

    start, cpu, started = clock(), process_cpu(), time.perf_counter()
    try:
        from .repair import pipeline  # noqa: F401
    except Exception:  # noqa: BLE001
        return None
    return KernelLoad(start, clock(), process_cpu() - cpu, snapshot(time.perf_counter() - started))


def start_repair(model, folder: Path, warnings: list[str], progress=None, timeline=None,
                 hand_over: bool = False, close_in_child: tuple[int, ...] = (), meanwhile=None,
                 more_warnings=None, on_brep=None, prepared=None) -> "RepairInFlight":
    """The repair and its files started in a forked child (`can_repair_apart` must hold).
    Returns once the child is done, or with `hand_over` (and the memory for it,
    `room_to_overlap`) once it has sent the mesher's manifest, as soon as geometry.brep is
    written (without the STEP's face list, which comes with the STEP and is of no use to
    a mesher), the child going on with the other three files. An error or a death of the
    child before then is raised here. `manifest`: the one the child sent (manifest.json's,
    or the mesher's), as a `mesher.manifest.ReceivedManifest` (read when first asked
    for, once the mesh is back); `finish()` gives the `RepairedApart` once the child is done. `close_in_child`:
    this process's file descriptors the child must not keep open (a pipe whose reader
    waits for its end; a child forked ahead, `prefork`, has none of them). The child forked
    ahead gets the job if there is one. `meanwhile()`: called once the child has its job,
    before its answers are waited for (what this process will need after the repair,
    loaded while it repairs). `more_warnings()`: warnings for the report after
    `warnings`, worked out here while the child forked ahead repairs (sent after its
    job; before the fork where there is no such child). `on_brep(said)`: called once the
    child, handing over, has written geometry.brep, before its manifest is made (once at
    most; the file may be written again if the fuse is repeated), with what the child
    says of it: {"tolerance": the model's, which the manifest will hold}. `prepared`:
    `prepared_ahead`'s, done already by the caller (else done here where it applies)."""
    origin = timeline.origin if timeline is not None else None
    if prepared is None:
        prepared = prepared_ahead(model, progress, timeline)
    waiting = _take_prefork()
    if waiting is not None:
        flight = RepairInFlight(model, waiting.answers, waiting.pid, progress, timeline, on_brep)
        try:
            try:
                job = (model, folder, warnings, progress is not None, origin, hand_over, more_warnings is not None,
                       prepared)
                waiting.jobs.send_bytes(pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))
                if more_warnings is not None:
                    waiting.jobs.send_bytes(pickle.dumps(more_warnings(), protocol=pickle.HIGHEST_PROTOCOL))
            except OSError:
                pass  # it died while loading: named below, as a child that ended without a result
            finally:
                waiting.jobs.close()
        except BaseException:
            flight.abandon()
            raise
    else:
        if more_warnings is not None:
            warnings = warnings + more_warnings()
        read_end, write_end = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            os.close(read_end)
            for fd in close_in_child:
                os.close(fd)
            _child(model, folder, warnings, Connection(write_end), progress is not None, origin, hand_over)
        os.close(write_end)
        flight = RepairInFlight(model, Connection(read_end), pid, progress, timeline, on_brep)
    try:
        if meanwhile is not None:
            meanwhile()
        flight.read_until_manifest()
    except BaseException:
        flight.abandon()
        raise
    return flight


PREPARE_HERE_UP_TO_PLATES = 400
"""A model of at most this many plates is prepared by the command (`prepared_ahead`,
before the meshing process starts) while the child forked ahead loads the kernel (about
a second), which the preparation then takes no longer than (about 2.5 ms a plate: G1's
43 plates 0.13 s; its child starts on the shapes 0.15-0.2 s sooner). A larger model's preparation would keep the child waiting past the kernel's
loading, and the validation's advice, worked out here after it, would then share the
cores with the child's build on both of them (30 x 30 grid: the preparation 7.3 s here
against 7.0 s in the child, the build 1.6 s longer): the child prepares it."""


def prepared_ahead(model, progress=None, timeline=None):
    """The model prepared here (`prepare_here`) where a child forked ahead is still
    loading the kernel and the model is small enough (`PREPARE_HERE_UP_TO_PLATES`);
    else None (the child prepares it)."""
    if _preforked is None or not can_repair_apart() or len(model.plates) > PREPARE_HERE_UP_TO_PLATES:
        return None
    return prepare_here(model, progress, timeline)


def prepare_here(model, progress=None, timeline=None):
    """The model's kernel-free steps (`repair.prepare.prepare`) in this process, their
    spans in `timeline` ("repair.snap", "repair.layouts") and their costs named as this
    process's, for a child that is still loading the kernel."""
    from mesher.timeline import StepRecorder, Timeline

    from .repair.prepare import prepare

    timeline = timeline if timeline is not None else Timeline()
    steps = StepRecorder(timeline, "repair", progress)
    try:
        prepared = prepare(model, steps)
    finally:
        steps.finish()
    prepared.process = timeline.process
    return prepared


class RepairInFlight:
    """A repair child being waited for: `manifest` once it has sent one, `finish()` for the
    rest, `abandon()` to end it (the caller failing)."""

    def __init__(self, model, channel: Connection, pid: int, progress, timeline, on_brep=None):
        self.model, self.channel, self.pid = model, channel, pid
        self.progress, self.timeline, self.on_brep = progress, timeline, on_brep
        self.manifest = None
        self.handed_over = False
        """Whether the child sent the mesher's manifest before writing its other files."""
        self.answer = None
        self.status = 0
        self.reader: threading.Thread | None = None
        self.result: RepairedApart | None = None

    def read_until_manifest(self) -> None:
        """The child's progress relayed until it hands the manifest over early or answers;
        then a thread takes whatever it sends after (its answer), so that it can end."""
        while self.answer is None and not self.handed_over and self._receive(relay=True):
            pass
        if self.answer is None and self.handed_over:
            self.reader = threading.Thread(target=self._read_rest, name="repair child", daemon=True)
            self.reader.start()
            return
        self._reap()
        if self.answer is None or self.answer[0] == "error":
            self._raise()

    def _receive(self, relay: bool) -> bool:
        """One message from the child; False at its end."""
        try:
            data = self.channel.recv_bytes()
        except (EOFError, OSError):
            return False
        with collector_paused():  # a large manifest is millions of objects, none in a cycle
            kind, payload = pickle.loads(data)
        if kind == "progress":
            if relay and self.progress is not None:
                self.progress(payload)
        elif kind == "brep written":
            if self.on_brep is not None:
                self.on_brep(payload)
        elif kind in ("manifest", "handed over"):
            # its bytes go on to the mesher as they came, and are read here once the mesh is back
            self.manifest = manifest_io.ReceivedManifest(*payload)
            self.handed_over = kind == "handed over"
        else:
            self.answer = (kind, payload)
        return True

    def _read_rest(self) -> None:
        while self.answer is None and self._receive(relay=False):  # its progress now: the meshing's bar shows
            pass
        self._reap()

    def _reap(self) -> None:
        if self.pid:
            _, self.status = os.waitpid(self.pid, 0)
            self.pid = 0
        self.channel.close()

    def finish(self) -> RepairedApart:
        """The child's answer, once it is done (its error raised here)."""
        if self.result is not None:
            return self.result
        if self.reader is not None:
            self.reader.join()
        self._raise()
        report, snapped, spans = self.answer[1]
        if self.timeline is not None:
            self.timeline.extend(spans)
        self.result = RepairedApart(report, snapped, manifest_io.loaded(self.manifest))
        return self.result

    def _raise(self) -> None:
        if self.answer is None:
            raise GeometryError(f"{self.model.name}: the repair process ended without a result ({_how(self.status)})")
        if self.answer[0] == "error":
            raise self.answer[1]

    def abandon(self) -> None:
        """End the child if it still runs (a caller that is failing)."""
        if self.pid:
            kill_child(self.pid)
        if self.reader is not None:
            self.reader.join()
        else:
            self._reap()


def _in_this_process(model, folder: Path, warnings: list[str], progress, timeline=None, release: bool = False,
                     on_manifest=None, loaded: KernelLoad | None = None, prepared=None):
    """`release`: for the child, which keeps only the report and the model: the shape and
    the manifest go as soon as the files have what they need of them, the manifest to
    `on_manifest` first (`api.write_repair_rest`)."""
    from . import api

    repaired = _repaired(model, warnings, progress, timeline, loaded=loaded, prepared=prepared)
    api.write_repair_files(repaired, folder, progress=progress, timeline=timeline, release=release,
                           on_manifest=on_manifest)
    return repaired


def _repaired(model, warnings, progress, timeline, defer_shape_checks: bool = False,
              loaded: KernelLoad | None = None, on_shape=None, prepared=None):
    """`api.repair`, the reader's warnings first in its report (`warnings`: a list, or
    `_Later`, those still to come from the command)."""
    from . import api

    repaired = api.repair(model, progress=progress, timeline=timeline, defer_shape_checks=defer_shape_checks,
                          kernel_loaded=loaded, on_shape=on_shape, prepared=prepared)
    if isinstance(warnings, _Later):
        warnings = warnings.all()
    repaired.report["warnings"] = warnings + repaired.report["warnings"]
    return repaired


class _Later:
    """Warnings known at the job's start, then more that the command sends while the
    repair runs (`start_repair`), taken by a thread as soon as they come: the command,
    which relays the repair's progress only once it has sent them, must never wait for
    the repair to read them."""

    def __init__(self, first: list[str], source: Connection):
        self.first, self.source = first, source
        self.more: list[str] | None = None
        self.reader = threading.Thread(target=self._read, name="more warnings", daemon=True)
        self.reader.start()

    def _read(self) -> None:
        try:
            self.more = pickle.loads(self.source.recv_bytes())
        except (EOFError, OSError):
            pass
        finally:
            self.source.close()

    def all(self) -> list[str]:
        self.reader.join()
        if self.more is None:
            raise GeometryError("the command ended before it sent the rest of its warnings")
        return list(self.first) + list(self.more)


class _OneAtATime:
    """The child's connection to the command, each message sent whole: the main thread
    sends the progress and the answers, the thread waiting for geometry.brep's writer
    (`api.BrepWritten`) says when the file is written."""

    def __init__(self, connection: Connection):
        self.connection = connection
        self.lock = threading.Lock()

    def send(self, message) -> None:
        with self.lock:
            self.connection.send(message)


def _complete_shape_checks(repaired, timeline) -> None:
    """The shape checks `_handing_over` left until the mesher had its manifest."""
    from mesher.timeline import Timeline

    from .repair.pipeline import complete_shape_checks

    with (timeline or Timeline()).span("repair.short edges and sharp corners"):
        complete_shape_checks(repaired)


def _child(model, folder: Path, warnings: list[str], channel: Connection, with_progress: bool,
           origin: float | None, hand_over: bool = False, loaded: KernelLoad | None = None,
           more_warnings: Connection | None = None, prepared=None) -> None:
    """`more_warnings`: where the warnings that follow `warnings` come from once the
    repair is done (`start_repair(more_warnings=)`); `prepared`: the model's kernel-free
    steps, done by the command (`prepare_here`)."""
    if more_warnings is not None:
        warnings = _Later(warnings, more_warnings)
    channel = _OneAtATime(channel)
    code = 0
    try:
        from mesher.resources import small_numpy_pages
        from mesher.timeline import Timeline

        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler raises for the parent's own cleanup
        small_numpy_pages()  # where a library caller's process forked it: this child is ours all the same
        send = (lambda item: channel.send(("progress", item))) if with_progress else None
        timeline = Timeline(origin=origin, process="shipcad.repair") if origin is not None else None
        if hand_over:
            repaired = _handing_over(model, folder, warnings, send, timeline, channel, loaded, prepared)
        else:
            repaired = _in_this_process(model, folder, warnings, send, timeline, release=True,
                                        on_manifest=lambda manifest: channel.send(("manifest", _manifest_payload(manifest))),
                                        loaded=loaded, prepared=prepared)
        channel.send(("done", (repaired.report, repaired.model, timeline.spans if timeline is not None else [])))
    except BaseException as exc:  # noqa: BLE001 - every failure goes back to be raised there
        code = 1
        try:
            pickle.loads(pickle.dumps(exc))  # the parent must be able to rebuild it
        except Exception:  # noqa: BLE001
            exc = GeometryError(f"{model.name}: repair: {type(exc).__name__}: {exc}")
        try:
            channel.send(("error", exc))
        except OSError:
            pass
    finally:
        os._exit(code)  # not the parent's exit handlers, buffers or locks


OVERLAP_ROOM = 2.0
"""The child writes the STEP while the mesher works only where the system has at least
this many times the child's peak memory available: the meshing process grows to about
the repair's size meanwhile (30 x 30 grid: the worker 1.3 GB, the child writing the STEP
1.3 GB, its peak 1.5 GB). With less, it writes all four files first, as without
`hand_over`, and no more memory is held at once than then."""


READ_AHEAD_FROM_PLATES = 2000
"""The plates from which geometry.brep is written before the manifest is made, for the
meshing process to read meanwhile (`_handing_over`). The reading then shares the two
cores with the description and the check of the fuse's result beside it: the 30 x 30
grid (2,881 plates) ran 2-11 s faster for it, in alternated pairs, but the 15 x 15 grid
(766 plates), whose check runs through most of its 4 s description, 1-4 s slower."""


def room_to_overlap() -> bool:
    from mesher.resources import available_mb, peak_rss_mb

    available = available_mb()
    return available is None or available >= OVERLAP_ROOM * peak_rss_mb()


def _handing_over(model, folder: Path, warnings: list[str], send, timeline, channel: Connection,
                  loaded: KernelLoad | None = None, prepared=None):
    """The repair, geometry.brep, the mesher's manifest sent, then the shape checks
    (warnings and report sections the mesher does not need: `pipeline.complete_shape_checks`)
    and the other three files (`api.write_repair_rest`, the shape and manifest let go
    before the STEP's transfer); where the memory is short (`room_to_overlap`), the
    checks and the four files first. geometry.brep is written as soon as the shape is
    known, in the description, where the memory allows the meshing process to read it
    meanwhile (`api.BrepWritten`; "brep written" tells the command)."""
    from mesher.progress import counted
    from mesher.resources import return_free_memory

    from . import api

    # the model's tolerance, the manifest's to be: the meshing process measures the text with it meanwhile
    written = api.BrepWritten(folder, timeline,
                              then=lambda: channel.send(("brep written", {"tolerance": model.tolerance})))

    def on_shape(shape) -> None:
        if len(model.plates) >= READ_AHEAD_FROM_PLATES and room_to_overlap():
            written(shape)

    try:
        repaired = _repaired(model, warnings, send, timeline, defer_shape_checks=True, loaded=loaded,
                             on_shape=on_shape, prepared=prepared)
    except BaseException:
        written.abandon()  # no writer left to put a file in the folder the command removes
        raise
    if not room_to_overlap():
        _complete_shape_checks(repaired, timeline)
        api.write_repair_files(repaired, folder, progress=send, timeline=timeline, release=True,
                               on_manifest=lambda manifest: channel.send(("manifest", _manifest_payload(manifest))),
                               written=written)
        return repaired
    tick = counted(send, "write geometry", api.REPAIR_OUTPUTS, "files")
    tick(0)
    api.write_brep_file(repaired, folder, timeline, written)
    tick(1)
    channel.send(("handed over", _manifest_payload(repaired.manifest)))  # before the STEP's face list is set: the mesher's
    return_free_memory()  # what the fuse freed, back to the system while the mesher works
    _complete_shape_checks(repaired, timeline)
    api.write_repair_rest(repaired, folder, (), None, timeline, release=True)
    return repaired


def _manifest_payload(manifest) -> tuple:
    """What the child sends of the manifest: its pickle, and the summary the command
    needs before it reads it (`mesher.manifest.ReceivedManifest`)."""
    return manifest_io.to_pickle(manifest), manifest_io.summary(manifest)


def _how(status: int) -> str:
    if os.WIFSIGNALED(status):
        number = os.WTERMSIG(status)
        return f"killed by {signal.Signals(number).name}" if number in signal.Signals._value2member_map_ else f"signal {number}"
    return f"exit code {os.WEXITSTATUS(status)}"
