"""The repair and its files in a process of their own, that ends before meshing starts.

The repair holds the geometry kernel (about 300 MB once loaded) and, at its peak, the
fuse's working memory; a process gives back neither to the system while it lives. So
`run` forks a child that repairs the model and writes the four files into the folder
the caller owns, sends back the manifest, the report and the snapped model, and exits: the command's
own process never loads OCP and stays small while the mesher's process and the scoring
after it run. Progress and errors come back through a pipe as they happen: an error is
raised again here as the same exception (the same exit code and line), a child that
dies without a word is named. Where fork is not available, or this process has
loaded the kernel already (a library caller, a test), the work runs in this process.
"""
from __future__ import annotations

import os
import pickle
import signal
import sys
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path

from .errors import GeometryError
from .model import Model


@dataclass
class RepairedApart:
    """What this process keeps of a repair done in the child: its report, the snapped
    model and the manifest (`mesher.manifest.Manifest`, the one manifest.json holds; the
    child sends it as soon as the file is written, while it writes the STEP, and this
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
    if not hasattr(os, "fork") or "OCP" in sys.modules:
        # a process that has loaded the kernel may hold OCCT's worker threads, which a
        # forked child would wait for forever; it keeps the kernel's memory anyway
        return _in_this_process(model, folder, warnings, progress, timeline)
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        os.close(read_end)
        _child(model, folder, warnings, Connection(write_end), progress is not None,
               timeline.origin if timeline is not None else None)
    os.close(write_end)
    channel = Connection(read_end)
    answer = manifest = None
    try:
        while answer is None:
            try:
                kind, payload = channel.recv()
            except EOFError:
                break
            if kind == "progress":
                progress(payload)
            elif kind == "manifest":
                manifest = payload
            else:
                answer = (kind, payload)
        _, status = os.waitpid(pid, 0)
        pid = 0
    finally:
        channel.close()
        if pid:  # interrupted here: the child goes too
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
    if answer is None:
        raise GeometryError(f"{model.name}: the repair process ended without a result ({_how(status)})")
    kind, payload = answer
    if kind == "error":
        raise payload
    report, snapped, spans = payload
    if timeline is not None:
        timeline.extend(spans)
    return RepairedApart(report, snapped, manifest)


def _in_this_process(model, folder: Path, warnings: list[str], progress, timeline=None, release: bool = False,
                     on_manifest=None):
    """`release`: for the child, which keeps only the report and the model: the shape and
    the manifest go as soon as the files have what they need of them, the manifest to
    `on_manifest` first (`api.write_repair_rest`)."""
    from . import api

    repaired = api.repair(model, progress=progress, timeline=timeline)
    repaired.report["warnings"] = warnings + repaired.report["warnings"]
    api.write_repair_files(repaired, folder, progress=progress, timeline=timeline, release=release,
                           on_manifest=on_manifest)
    return repaired


def _child(model, folder: Path, warnings: list[str], channel: Connection, with_progress: bool,
           origin: float | None) -> None:
    code = 0
    try:
        from mesher.timeline import Timeline

        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler raises for the parent's own cleanup
        send = (lambda item: channel.send(("progress", item))) if with_progress else None
        timeline = Timeline(origin=origin, process="shipcad.repair") if origin is not None else None
        repaired = _in_this_process(model, folder, warnings, send, timeline, release=True,
                                    on_manifest=lambda manifest: channel.send(("manifest", manifest)))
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


def _how(status: int) -> str:
    if os.WIFSIGNALED(status):
        number = os.WTERMSIG(status)
        return f"killed by {signal.Signals(number).name}" if number in signal.Signals._value2member_map_ else f"signal {number}"
    return f"exit code {os.WEXITSTATUS(status)}"
