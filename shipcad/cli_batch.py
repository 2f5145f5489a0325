"""The `batch` subcommand: many models through `run`, one worker process each."""
from __future__ import annotations

import sys
from pathlib import Path

EXIT_SOME_FAILED = 1


def cmd_batch(args) -> int:
    from .batch import GOOD, SUMMARY_NAME, run_batch, summary_table

    run_args: list[str] = []
    if args.force:
        run_args.append("--force")
    if args.tolerance is not None:
        run_args += ["--tolerance", repr(args.tolerance)]
    if args.backend is not None:
        run_args += ["--backend", args.backend]
    if args.size is not None:
        run_args += ["--size", repr(args.size)]
    if args.tau_min is not None:
        run_args += ["--tau-min", repr(args.tau_min)]
    progress = None if args.quiet else (lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    results = run_batch(args.inputs, args.output, jobs=args.jobs, timeout=args.timeout,
                        run_args=tuple(run_args), progress=progress)
    if args.json:
        print((Path(args.output) / SUMMARY_NAME).read_text().rstrip())
    else:
        print(summary_table(results))
    return 0 if all(r.status in GOOD for r in results) else EXIT_SOME_FAILED


def add_batch_command(sub, common) -> None:
    from .batch import DEFAULT_TIMEOUT, default_jobs

    p = sub.add_parser("batch", help="run many models (repair + mesh), each in its own process; summary table")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="model files, or folders of them")
    p.add_argument("-o", "--output", required=True, help="results folder: one sub-folder per model")
    p.add_argument("--jobs", type=int, default=default_jobs(), help="models at a time (default min(2, CPUs))")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                   help=f"seconds per model before it is killed (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--tolerance", type=float, default=None, help="modelling tolerance in mm for every model")
    p.add_argument("--backend", default=None, help="mesher backend (as for `shipcad run`)")
    p.add_argument("--size", type=float, default=None, help="global target element size in mm")
    p.add_argument("--tau-min", type=float, default=None, help="quality-flag threshold (as for `shipcad run`)")
    p.add_argument("--force", action="store_true", help="replace earlier results in the model folders")
    common(p)
    p.set_defaults(func=cmd_batch)
