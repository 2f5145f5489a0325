"""The `batch` subcommand: many models through `run`, one worker process each.

Exit code: that of the most severe model (see shipcad.batch: 1 failed/crashed/interrupted,
4 timeout, 2 bad input, 3 flagged, 0 all ok); 2 for a bad batch argument before any
work; 143 (130) when the batch itself is stopped by SIGTERM (SIGINT).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

from .errors import InputError


def check_run_options(args) -> list[str]:
    """The options passed on to every `shipcad run`, checked once here so that a bad one
    is refused before any worker starts; returns them as arguments of `run`."""
    run_args: list[str] = []
    if args.force:
        run_args.append("--force")
    if args.tolerance is not None:
        if not (math.isfinite(args.tolerance) and args.tolerance > 0):
            raise InputError(f"--tolerance {args.tolerance:g} must be a positive number of millimetres", "batch")
        run_args += ["--tolerance", repr(args.tolerance)]
    if args.backend is not None:
        from mesher.backends import BACKENDS

        if args.backend not in BACKENDS:
            raise InputError(f"--backend {args.backend} is not one of {', '.join(sorted(BACKENDS))}", "batch")
        run_args += ["--backend", args.backend]
    if args.size is not None:
        if not (math.isfinite(args.size) and args.size > 0):
            raise InputError(f"--size {args.size:g} must be a positive number of millimetres", "batch")
        run_args += ["--size", repr(args.size)]
    if args.tau_min is not None:
        if not (0 <= args.tau_min <= 100):
            raise InputError(f"--tau-min {args.tau_min:g} must be a share of quads from 0 to 100", "batch")
        run_args += ["--tau-min", repr(args.tau_min)]
    return run_args


def cmd_batch(args) -> int:
    from .batch import SUMMARY_NAME, BatchStopped, batch_exit_code, run_batch, summary_table

    run_args = check_run_options(args)
    progress = None if args.quiet else (lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    try:
        results = run_batch(args.inputs, args.output, jobs=args.jobs, timeout=args.timeout,
                            run_args=tuple(run_args), progress=progress, force=args.force)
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


def add_batch_command(sub, common) -> None:
    from .batch import DEFAULT_TIMEOUT, GRACE_S, default_jobs

    p = sub.add_parser("batch", help="run many models (repair + mesh), each in its own process; summary table",
                       description="Exit code: the most severe model's (1 failed, crashed or interrupted; "
                                   "4 timed out; 2 bad input; 3 flagged; 0 all ok); 2 for a bad argument; "
                                   f"143/130 on SIGTERM/SIGINT (workers get {GRACE_S:g} s to clean up).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="model files, or folders of them")
    p.add_argument("-o", "--output", required=True, help="results folder: one sub-folder per model")
    p.add_argument("--jobs", type=int, default=default_jobs(), help="models at a time (default min(2, CPUs))")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                   help=f"seconds per model before it is stopped (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--tolerance", type=float, default=None, help="modelling tolerance in mm for every model")
    p.add_argument("--backend", default=None, help="mesher backend (as for `shipcad run`)")
    p.add_argument("--size", type=float, default=None, help="global target element size in mm")
    p.add_argument("--tau-min", type=float, default=None, help="quality-flag threshold (as for `shipcad run`)")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier batch-summary.json and earlier results in the model folders")
    common(p)
    p.set_defaults(func=cmd_batch)
