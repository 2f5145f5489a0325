"""`shipcad batch --scheduler ADDRESS` / `--cluster local:N`: the batch's models as Dask tasks.

    shipcad batch models/ -o results/ --scheduler tcp://head:8786
    shipcad batch models/ -o results/ --cluster local:4          # a LocalCluster on loopback

Each model is one task (`model_task`). On the worker it runs in its own child process
(`python -m shipcad.batch`, exactly as the local batch runs it) under the batch's
timeout, so a crash of the geometry kernel or a hang ends that model, not the worker;
the child is SIGKILLed if its worker dies. No shared disk is assumed: the task carries
the input file's bytes, the child writes into a scratch folder on the worker, and the
task returns the output files as bytes in one result record; the client checks the
record and writes the files under `-o/<model>/` through `shipcad.outputs.OutputFolder`,
as `run` does (all or nothing). With `shared_output` the workers write `-o/<model>/`
themselves (a path every worker sees) and send back the record without files.

Faults: a worker that dies mid-task has its task rescheduled by Dask (up to
`distributed.scheduler.allowed-failures` times); a scheduler that goes away stops the
batch with one line (`SchedulerLost`, exit 1) after the results that had arrived are
written, and the summary says which models are missing (`--resume` runs only those).

What the client accepts from the cluster: it connects with `deserializers=("msgpack",)`,
so a task's result reaches it only as plain msgpack data (dicts, str, int, float, bool,
None, bytes): anything a worker could only send pickled is refused by distributed
before it is built. A failed task's exception (pickled by Dask) is never asked for: its
future's status alone is read. Every record is then checked field by field
(`check_record`) before a byte is written: its keys and their types, the status, and
the file names (only the names a `run` writes, no separators). Dask's own control
messages from the scheduler are still Dask's protocol: trust the scheduler you connect
to, and use TLS (`--tls-ca/--tls-cert/--tls-key` or the Dask configuration) beyond one
machine.
"""
from __future__ import annotations

import logging
import os
import re
import shutil
import signal
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from .batch import (GOOD, STATUSES, BatchStopped, ModelResult, Tally, _shown, _StopSignals, prepare_batch,
                    present_outputs, read_key_figures, replace_force, run_in_child, run_output_names,
                    write_record, write_summary)
from .errors import InputError, ShipcadError

LOCAL_PREFIX = "local:"
CONFIG_ADDRESS = "from-dask-config"
"""`--scheduler` given without an address: take it from the Dask configuration."""
RESULT_FORMAT = "shipcad-batch-result"
CONNECT_TIMEOUT_S = 20.0
RESULT_TIMEOUT_S = 600.0
"""To move one finished model's files from its worker (160 MB take 2.4 s on loopback)."""
POLL_S = 0.2
COUNTS_EVERY_S = 1.0
MAX_NAME = 100
_PLAIN_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class SchedulerLost(ShipcadError):
    """The scheduler went away while the batch ran; exit 1."""

    exit_code = 1

    def __init__(self, message: str, entity: str):
        super().__init__(f"{entity}: {message}")


class RecordError(Exception):
    """A result record from a worker that is not what `model_task` returns."""


def dask_missing() -> InputError:
    return InputError("needs Dask's distributed: pip install 'shipcad[dask]'", "batch --scheduler/--cluster")


def parse_local(text: str) -> int:
    """`local:N` -> N (worker processes of a LocalCluster)."""
    if not text.startswith(LOCAL_PREFIX):
        raise InputError(f"--cluster {text} must be local:N (N worker processes on this machine)", "batch")
    count = text[len(LOCAL_PREFIX):]
    if not count.isdigit() or int(count) < 1:
        raise InputError(f"--cluster {text}: N must be a whole number of at least 1", "batch")
    return int(count)


def configured_address() -> str:
    """The scheduler address of the Dask configuration (`scheduler-address`, which the
    environment variable DASK_SCHEDULER_ADDRESS sets)."""
    import dask

    address = dask.config.get("scheduler-address", None)
    if not address:
        raise InputError("--scheduler without an address needs one in the Dask configuration "
                         "(scheduler-address, or DASK_SCHEDULER_ADDRESS)", "batch")
    return str(address)


def check_address(address: str) -> str:
    """An address given to --scheduler: PROTOCOL://HOST:PORT or HOST:PORT, not an input taken for one."""
    if Path(address).exists() or not re.match(r"^([a-z][a-z0-9+.-]*://)?[^\s/]+:\d+/?$", address):
        raise InputError(f"--scheduler {_shown(address)} is not a scheduler address (tcp://HOST:PORT); "
                         "to take it from the Dask configuration, give the inputs before --scheduler", "batch")
    return address


def security_for(tls_ca: str | None, tls_cert: str | None, tls_key: str | None, local: bool = False):
    """A `distributed.security.Security`: from the three files when given (all three, or
    none), else from the Dask configuration (`distributed.comm.tls.*`)."""
    from distributed.security import Security

    given = [tls_ca, tls_cert, tls_key]
    if not any(given):
        return Security()
    if not all(given):
        raise InputError("--tls-ca, --tls-cert and --tls-key go together", "batch")
    for option, path in zip(("--tls-ca", "--tls-cert", "--tls-key"), given):
        if not Path(path).is_file():
            raise InputError(f"{option} {_shown(path)} is not a file", "batch")
    roles = dict(tls_client_cert=tls_cert, tls_client_key=tls_key)
    if local:  # our own LocalCluster: its scheduler and workers use the same certificate
        roles.update(tls_scheduler_cert=tls_cert, tls_scheduler_key=tls_key, tls_worker_cert=tls_cert,
                     tls_worker_key=tls_key)
    return Security(tls_ca_file=tls_ca, require_encryption=True, **roles)


# --------------------------------------------------------------------------- on the worker
def _worker_threads() -> int:
    try:
        from distributed import get_worker

        return max(1, int(get_worker().state.nthreads))
    except (ImportError, ValueError, AttributeError):
        return 1


def _scratch() -> str | None:
    """The worker's own local directory (Dask removes it with a dead worker), else the temp folder."""
    try:
        from distributed import get_worker

        return get_worker().local_directory
    except (ImportError, ValueError, AttributeError):
        return None


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError, AttributeError):
        return "?"


def _cancellation():
    """A function telling whether this task's batch has let it go (the client cancelled
    it or went away: the worker then releases the task), or None outside a Dask task."""
    try:
        from distributed import get_worker
        from distributed.worker import thread_state

        worker, key = get_worker(), thread_state.key
    except (ImportError, ValueError, AttributeError):
        return None

    def cancelled() -> bool:
        task = worker.state.tasks.get(key)
        return task is None or task.state in ("cancelled", "released", "forgotten")

    return cancelled


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


MESH_JOBS_ENV = "SHIPCAD_MESH_JOBS"


def mesh_jobs(given: int | None) -> int:
    """Processes for one model's meshing on this worker (the meshes do not depend on it):
    SHIPCAD_MESH_JOBS in the worker's environment (several workers on one host), else what
    the client knows (its own LocalCluster), else the worker's cores shared among its threads."""
    text = os.environ.get(MESH_JOBS_ENV, "")
    if text.isdigit() and int(text) >= 1:
        return int(text)
    if isinstance(given, int) and given >= 1:
        return given
    return max(1, _cores() // _worker_threads())


def model_task(payload: dict) -> dict:
    """One model on a Dask worker: the input's bytes in, a result record out (see
    `check_record`). Never raises for anything the model does: a failure is a status."""
    from .api import RunOptions

    start = time.monotonic()
    options = RunOptions.from_json(payload["options"])
    options = replace(options, mesh=replace(options.mesh, jobs=mesh_jobs(payload.get("mesh_jobs"))))
    work = Path(tempfile.mkdtemp(prefix="shipcad-task-", dir=_scratch()))
    try:
        source = work / "input"
        source.mkdir()
        input_path = source / payload["input_name"]
        input_path.write_bytes(payload["input"])
        shared = payload.get("shared_output")
        out = Path(shared) if shared else work / "output" / payload["model"]
        r = ModelResult(model=payload["model"], input=str(input_path), output=str(out))
        run_in_child(r, options, payload.get("timeout"), die_with_parent=True, cancelled=_cancellation())
        files = {}
        if r.status in GOOD and not shared:
            files = {name: (out / name).read_bytes() for name in present_outputs(out)}
        return {"format": RESULT_FORMAT, "version": 1, "model": r.model, "status": r.status,
                "exit_code": r.exit_code, "time_s": round(time.monotonic() - start, 2),
                "child_time_s": r.time_s, "message": r.message, "measures": dict(r.measures),
                "web_exact": r.web_exact, "web_lines": r.web_lines, "quality_flag": r.quality_flag,
                "peak_rss_mb": r.peak_rss_mb, "worker": _worker_name(), "files": files}
    finally:
        shutil.rmtree(work, ignore_errors=True)


# --------------------------------------------------------------------------- checking a record
_FIELDS = {"format": (str,), "version": (int,), "model": (str,), "status": (str,), "exit_code": (int, type(None)),
           "time_s": (int, float), "child_time_s": (int, float), "message": (str,), "measures": (dict,),
           "web_exact": (int, type(None)), "web_lines": (int, type(None)), "quality_flag": (bool, type(None)),
           "peak_rss_mb": (int, float, type(None)), "worker": (str,), "files": (dict,)}


def check_record(record, model: str, allowed_files: tuple[str, ...]) -> dict:
    """The record `model_task` returns for `model`, or RecordError naming the field that is not."""
    from metrics.measures import PAPER

    if not isinstance(record, dict):
        raise RecordError(f"the result is a {type(record).__name__}, not a record")
    if set(record) != set(_FIELDS):
        odd = sorted(set(record) ^ set(_FIELDS), key=str)
        raise RecordError(f"the result's fields differ from a record's: {', '.join(map(str, odd))[:200]}")
    for key, types in _FIELDS.items():
        value = record[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise RecordError(f"field {key} is a {type(value).__name__}")
    if record["format"] != RESULT_FORMAT or record["version"] != 1:
        raise RecordError(f"field format is {record['format']!r} version {record['version']!r}")
    if record["model"] != model:
        raise RecordError(f"field model is {_shown(record['model'])[:100]!r}, not {model!r}")
    if record["status"] not in STATUSES:
        raise RecordError(f"field status {_shown(record['status'])[:40]!r} is not a status")
    known = {m.key for m in PAPER}
    for key, value in record["measures"].items():
        if key not in known or not (value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))):
            raise RecordError(f"field measures.{_shown(str(key))[:40]} is not a measure's value")
    for name, data in record["files"].items():
        if (not isinstance(name, str) or len(name) > MAX_NAME or not _PLAIN_NAME.match(name)
                or name not in allowed_files):
            raise RecordError(f"field files names {_shown(str(name))[:100]!r}, not a file `run` writes")
        if not isinstance(data, bytes):
            raise RecordError(f"field files.{name} is a {type(data).__name__}, not bytes")
    if record["files"] and record["status"] not in GOOD:
        raise RecordError(f"field files: a {record['status']} model has no outputs")
    return record


def apply_record(r: ModelResult, record: dict) -> None:
    r.status, r.exit_code, r.message = record["status"], record["exit_code"], record["message"]
    r.time_s = float(record["time_s"])
    r.measures = dict(record["measures"])
    r.web_exact, r.web_lines = record["web_exact"], record["web_lines"]
    r.quality_flag, r.peak_rss_mb, r.worker = record["quality_flag"], record["peak_rss_mb"], record["worker"]


def write_outputs(r: ModelResult, files: dict, force: bool) -> None:
    """The files of one model under its folder, swapped in whole, with its batch record."""
    from .outputs import OutputFolder

    folder = Path(r.output)
    with OutputFolder(folder, run_output_names(), force=force) as out:
        for name in sorted(files):
            (out.path / name).write_bytes(files[name])
    write_record(folder, r, sorted(files))


def _earlier_outputs(r: ModelResult) -> str | None:
    """As `run` refuses a folder holding earlier results without --force (checked before any work)."""
    folder = Path(r.output)
    present = [name for name in run_output_names() if (folder / name).exists()]
    if present:
        return f"output {folder}: already holds {present[0]} from an earlier run; use --force to replace it"
    return None


# --------------------------------------------------------------------------- the client
def _quiet_dask(verbose: bool) -> None:
    """distributed logs to stderr (tracebacks when a scheduler goes away); the batch reports
    its own failures in one line, so in this process its logs go nowhere unless -v."""
    if verbose:
        return
    import distributed  # noqa: F401  (configures its loggers first)

    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] in ("distributed", "tornado", "asyncio")]
    for name in {"distributed", "tornado", "asyncio", *names}:
        logger = logging.getLogger(name)
        for handler in list(logger.handlers):
            logger.removeHandler(handler)
        logger.addHandler(logging.NullHandler())
        logger.propagate = False


def start_local_cluster(workers: int, security):
    """A LocalCluster of `workers` processes, one thread each, listening on loopback only, no dashboards."""
    from distributed import LocalCluster

    tls = security is not None and security.require_encryption
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        scheduler_port=0, dashboard_address=None, worker_dashboard_address=None,
                        protocol="tls://" if tls else "tcp://", security=security,
                        silence_logs=logging.CRITICAL, memory_limit=0)


def connect_timeout() -> float:
    """Seconds to reach the scheduler: the Dask configuration's distributed.comm.timeouts.connect."""
    import dask
    from dask.utils import parse_timedelta

    return float(parse_timedelta(dask.config.get("distributed.comm.timeouts.connect", CONNECT_TIMEOUT_S), "s"))


def connect(address: str, security, timeout: float | None = None):
    from distributed import Client

    timeout = connect_timeout() if timeout is None else timeout
    try:
        # results through the scheduler: the client need not reach the workers
        return Client(address, security=security, timeout=timeout, deserializers=("msgpack",),
                      direct_to_workers=False, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot connect: {_reason(exc)}", f"scheduler {address}") from None
    except ValueError as exc:  # an address distributed cannot parse, a TLS address without certificates
        raise InputError(f"is not usable: {_reason(exc)}", f"scheduler {address}") from None


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text[:200]


def run_cluster_batch(inputs, folder, *, scheduler: str | None = None, local_workers: int | None = None,
                      security=None, timeout: float | None = None, options=None, progress=None,
                      force: bool = False, resume: bool = False, shared_output: bool = False,
                      verbose: bool = False) -> list[ModelResult]:
    """The batch on a Dask cluster (a scheduler's address, or `local_workers` processes
    here); results, batch-summary.json and batch-report.html as `batch.run_batch` gives.
    Raises SchedulerLost (after writing what came back and the summary) when the
    scheduler goes away, BatchStopped on SIGTERM/SIGINT."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise dask_missing() from None
    existed = Path(folder).exists()
    options, paths, folder, results = prepare_batch(inputs, folder, 1, timeout, options, force, resume)
    _quiet_dask(verbose)
    replace_earlier = options.force or resume
    worker_options = replace_force(options, replace_earlier)
    todo, refused = [], []
    for path, r in zip(paths, results):
        if r.resumed:
            continue
        earlier = None if (replace_earlier or shared_output) else _earlier_outputs(r)
        if earlier:
            r.status, r.exit_code, r.message = "bad-input", 2, earlier
            refused.append(r)
        else:
            todo.append((path, r))
    t0 = time.monotonic()
    if not todo:  # every model resumed or refused: no cluster needed
        tally = Tally(results, progress)
        for r in refused:
            tally.ended(r)
        tally.close()
        write_summary(results, folder, None, timeout, time.monotonic() - t0, engine=f"dask {scheduler or f'local:{local_workers}'} (not needed)")
        return results
    cluster = start_local_cluster(local_workers, security) if local_workers else None
    address = cluster.scheduler_address if cluster else scheduler
    shown = f"local:{local_workers}" if cluster else address
    try:
        client = connect(address, security)
    except BaseException:
        if cluster:
            cluster.close()
        if not existed and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()  # nothing ran: leave nothing behind
        raise
    tally = Tally(results, progress)
    for r in refused:
        tally.ended(r)
    error = stopped_by = None
    try:
        threads = _threads(client)
        with _StopSignals() as stop:
            # our own LocalCluster's workers share this machine's cores, as the local pool's do
            shared_cores = max(1, _cores() // local_workers) if local_workers else None
            futures = _submit(client, todo, worker_options, timeout, shared_output, shared_cores)
            try:
                error, unfinished = _collect(client, futures, tally, stop, replace_earlier)
            finally:
                tally.close()
            stopped_by = stop.signum
            if stopped_by is not None:
                _cancel(client, futures)
            _mark_unfinished(unfinished, stopped_by)
            write_summary(results, folder, threads, timeout, time.monotonic() - t0, stopped_by,
                          engine=f"dask {shown}", error=error)
    finally:
        _close(client, cluster)
    if stopped_by is not None:
        raise BatchStopped(stopped_by, results)
    if error:
        lost = SchedulerLost(error, f"scheduler {shown}")
        lost.results = results
        raise lost
    return results


def _threads(client) -> int | None:
    try:
        return sum(client.nthreads().values())
    except Exception:
        return None


def _submit(client, todo, options, timeout, shared_output: bool, mesh_jobs: int | None = None) -> dict:
    """One task per model; keys unique to this batch (two batches of the same models on one
    scheduler must not share a task: their output folders differ)."""
    import uuid

    futures = {}
    text = options.to_json()
    batch = uuid.uuid4().hex[:8]
    for path, r in todo:
        payload = {"model": r.model, "input_name": path.name, "input": path.read_bytes(), "options": text,
                   "timeout": timeout, "mesh_jobs": mesh_jobs,
                   "shared_output": str(Path(r.output).resolve()) if shared_output else None}
        key = f"shipcad-{batch}-{r.model}-{r.source_sha256[:12]}"
        futures[client.submit(model_task, payload, key=key, pure=False)] = r
    return futures


def _collect(client, futures: dict, tally: Tally, stop, replace_earlier: bool):
    """Take each result as it arrives and write it. Returns the error when the scheduler
    went away (else None) and the results that never came back."""
    allowed = run_output_names()
    waiting = dict(futures)
    running = 0
    counted = 0.0
    while waiting and stop.signum is None:
        for future in list(waiting):
            status = future.status
            if status == "pending":
                continue
            if status == "finished":
                try:
                    record = future.result(timeout=RESULT_TIMEOUT_S)
                except TypeError as exc:  # distributed refused data that is not plain msgpack
                    record = RecordError(f"not plain data ({_reason(exc)})")
                except Exception as exc:  # the scheduler went away between the two
                    return _lost(exc), list(waiting.values())
                r = waiting.pop(future)
                _take(r, record, allowed, replace_earlier)
            elif status == "error":
                r = waiting.pop(future)
                r.status, r.exit_code = "failed", None
                r.message = ("the task failed on the Dask worker (its workers died, or it raised; "
                             "distributed's exception is not loaded)")
            else:  # cancelled: only the scheduler's loss cancels our futures
                return _lost(None), list(waiting.values())
            future.release()
            tally.ended(r)
        if client.status != "running":
            return _lost(None), list(waiting.values())
        now = time.monotonic()
        if now - counted >= COUNTS_EVERY_S:
            running = _running(client, {f.key for f in waiting})
            counted = now
        tally.show(running)
        time.sleep(POLL_S)
    return None, list(waiting.values())


def _take(r: ModelResult, record, allowed, replace_earlier: bool) -> None:
    try:
        if isinstance(record, RecordError):
            raise record
        record = check_record(record, r.model, allowed)
    except RecordError as exc:
        r.status, r.exit_code, r.message = "failed", None, f"refused the worker's result: {exc}"
        return
    apply_record(r, record)
    files = record["files"]
    if r.status in GOOD and files:
        try:
            write_outputs(r, files, force=replace_earlier)
        except ShipcadError as exc:
            r.status, r.message = "failed", str(exc)
            r.exit_code = getattr(exc, "exit_code", 1)
    elif r.status in GOOD:  # --shared-output: the worker wrote the folder itself
        folder = Path(r.output)
        _read_report(r, folder)
        write_record(folder, r, present_outputs(folder))


def _read_report(r: ModelResult, folder: Path) -> None:
    import json

    try:
        read_key_figures(r, json.loads((folder / "report.json").read_text()))
    except (OSError, ValueError):
        r.message = r.message or f"no readable report.json in {folder}"


def _running(client, keys: set) -> int:
    """Tasks of ours a worker is executing now (at most its threads each)."""
    try:
        processing = client.processing()
        threads = client.nthreads()
    except Exception:
        return 0
    return sum(min(sum(1 for k in tasks if k in keys), threads.get(w, 1)) for w, tasks in processing.items())


def _lost(exc: BaseException | None) -> str:
    why = f" ({_reason(exc)})" if exc is not None else ""
    return (f"the scheduler went away{why}; the results that had come back are kept, the others are "
            "interrupted in batch-summary.json: run again with --resume for them")


def _mark_unfinished(unfinished: list[ModelResult], stopped_by: int | None) -> None:
    for r in unfinished:
        r.status, r.exit_code = "interrupted", None
        r.message = (f"the batch was stopped by {signal.Signals(stopped_by).name} before its result came back"
                     if stopped_by is not None else "the scheduler went away before its result came back")


def _cancel(client, futures: dict) -> None:
    try:
        client.cancel(list(futures), force=True)
    except Exception:
        pass


def _close(client, cluster) -> None:
    try:
        client.close(timeout=5)
    except Exception:
        pass
    if cluster is not None:
        try:
            cluster.close(timeout=10)
        except Exception:
            pass
