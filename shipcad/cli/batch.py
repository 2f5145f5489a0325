"""`shipcad batch INPUT... -o DIR`: many models through `run`, each in its own worker process.

Exit code: that of the most severe model (see shipcad.batch: 1 failed/crashed/interrupted,
4 timeout, 2 bad input, 3 flagged, 0 all ok); 2 for a bad batch argument before any
work; 143 (130) when the batch itself is stopped by SIGTERM (SIGINT).
"""
from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

from .common import add_common, add_mesh_options, mesh_settings, positive_int, positive_mm, positive_seconds


COMMANDS = {
    "batch": "run many models (repair + mesh), each in its own process; summary table",
}
"""Command name -> its one-line help (what `shipcad --help` lists without building the rest)."""


def add(sub) -> None:
    from ..batch import DEFAULT_TIMEOUT, GRACE_S, default_jobs

    p = sub.add_parser("batch", help=COMMANDS["batch"],
                       description="Exit code: the most severe model's (1 failed, crashed or interrupted; "
                                   "4 timed out; 2 bad input; 3 flagged; 0 all ok); 2 for a bad argument; "
                                   f"143/130 on SIGTERM/SIGINT (workers get {GRACE_S:g} s to clean up).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="model files, or folders of them")
    p.add_argument("-o", "--output", required=True, help="results folder: one sub-folder per model")
    p.add_argument("--jobs", type=positive_int, default=default_jobs(), help="models at a time (default min(2, CPUs))")
    p.add_argument("--timeout", type=positive_seconds, default=DEFAULT_TIMEOUT,
                   help=f"seconds per model before it is stopped (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--tolerance", type=positive_mm, default=None, help="modelling tolerance in mm for every model")
    add_mesh_options(p, force=False, jobs=False)
    p.add_argument("--force", action="store_true",
                   help="replace an earlier batch-summary.json and earlier results in the model folders")
    add_common(p)
    p.set_defaults(func=run)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def run(args) -> int:
    from ..api import RunOptions
    from ..batch import SUMMARY_NAME, BatchStopped, batch_exit_code, run_batch, summary_table

    # the cores are shared between the models running at once (the meshes do not depend on it)
    mesh = replace(mesh_settings(args), jobs=max(1, _cores() // args.jobs))
    options = RunOptions(tolerance=args.tolerance, mesh=mesh, force=args.force).check()
    progress = None if args.quiet else (lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    try:
        results = run_batch(args.inputs, args.output, jobs=args.jobs, timeout=args.timeout, options=options,
                            progress=progress, force=args.force)
    except BatchStopped as stopped:
        _print_results(args, stopped.results, summary_table, SUMMARY_NAME)
        print(stopped.word, file=sys.stderr)
        return stopped.exit_code
    _print_results(args, results, summary_table, SUMMARY_NAME)
    return batch_exit_code(results)


def _print_results(args, results, summary_table, summary_name) -> None:
    if args.json:
        text = (Path(args.output) / summary_name).read_text().rstrip()
    else:
        text = summary_table(results)
    encoding = getattr(sys.stdout, "encoding", None) or "utf-8"
    print(text.encode(encoding, "backslashreplace").decode(encoding), flush=True)
