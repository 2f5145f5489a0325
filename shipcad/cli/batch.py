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
    from ..cluster import CONFIG_ADDRESS

    p = sub.add_parser("batch", help=COMMANDS["batch"],
                       description="Exit code: the most severe model's (1 failed, crashed or interrupted; "
                                   "4 timed out; 2 bad input; 3 flagged; 0 all ok); 2 for a bad argument; "
                                   f"143/130 on SIGTERM/SIGINT (workers get {GRACE_S:g} s to clean up).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="model files, or folders of them")
    p.add_argument("-o", "--output", required=True, help="results folder: one sub-folder per model")
    p.add_argument("--jobs", type=positive_int, default=default_jobs(), help="models at a time in the local pool (default min(2, CPUs)); on Dask, "
                                                         "the workers' threads decide")
    p.add_argument("--timeout", type=positive_seconds, default=DEFAULT_TIMEOUT,
                   help=f"seconds per model before it is stopped (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--tolerance", type=positive_mm, default=None, help="modelling tolerance in mm for every model")
    add_mesh_options(p, force=False, jobs=False)
    p.add_argument("--force", action="store_true",
                   help="replace an earlier batch-summary.json and earlier results in the model folders")
    p.add_argument("--resume", action="store_true",
                   help="go on with an earlier batch in -o: skip the models whose outputs there are complete and "
                        "were made from the same input, options and shipcad version (their batch-record.json); "
                        "run the others, replacing what they left")
    where = p.add_argument_group("on a Dask cluster (pip install 'shipcad[dask]'; see docs/cluster.md)")
    run_on = where.add_mutually_exclusive_group()
    run_on.add_argument("--scheduler", nargs="?", const=CONFIG_ADDRESS, default=None, metavar="ADDRESS",
                        help="run each model as a task on the Dask scheduler at ADDRESS (tcp://HOST:PORT, "
                             "tls://HOST:PORT); without ADDRESS, the Dask configuration's scheduler-address "
                             "(DASK_SCHEDULER_ADDRESS). Without --scheduler or --cluster: the local process pool")
    run_on.add_argument("--cluster", metavar="local:N", default=None,
                        help="start a Dask LocalCluster of N worker processes on this machine, listening on "
                             "127.0.0.1 only, and run the models on it")
    where.add_argument("--shared-output", action="store_true",
                       help="the workers write each model's folder under -o themselves (-o must be the same path "
                            "on every worker: a shared file system); default: the outputs come back to this "
                            "machine as bytes and are written here")
    where.add_argument("--tls-ca", metavar="FILE", default=None,
                       help="CA certificate (PEM) the scheduler's certificate must be signed by; with --tls-cert "
                            "and --tls-key: TLS to the scheduler (default: the Dask configuration's "
                            "distributed.comm.tls settings)")
    where.add_argument("--tls-cert", metavar="FILE", default=None, help="this client's certificate (PEM)")
    where.add_argument("--tls-key", metavar="FILE", default=None, help="this client's private key (PEM)")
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
    from ..batch_progress import BatchProgress

    on_dask = args.scheduler is not None or args.cluster is not None
    if not on_dask and (args.shared_output or args.tls_ca or args.tls_cert or args.tls_key):
        from ..errors import InputError

        raise InputError("--shared-output and --tls-* go with --scheduler or --cluster", "batch")
    # the cores are shared between the models running at once (the meshes do not depend on it)
    mesh = replace(mesh_settings(args), jobs=max(1, _cores() // args.jobs))
    options = RunOptions(tolerance=args.tolerance, mesh=mesh, force=args.force).check()
    progress = None if args.quiet else BatchProgress()
    try:
        if on_dask:
            results = _on_dask(args, options, progress)
        else:
            results = run_batch(args.inputs, args.output, jobs=args.jobs, timeout=args.timeout, options=options,
                                progress=progress, force=args.force, resume=args.resume)
    except BatchStopped as stopped:
        _print_results(args, stopped.results, summary_table, SUMMARY_NAME)
        print(stopped.word, file=sys.stderr)
        return stopped.exit_code
    _print_results(args, results, summary_table, SUMMARY_NAME)
    return batch_exit_code(results)


def _on_dask(args, options, progress):
    """The batch on Dask; a lost scheduler prints what came back, then its one-line error (exit 1)."""
    import importlib.util

    from ..batch import SUMMARY_NAME, summary_table
    from ..cluster import (CONFIG_ADDRESS, SchedulerLost, check_address, configured_address, dask_missing,
                           parse_local, run_cluster_batch, security_for)

    workers = parse_local(args.cluster) if args.cluster is not None else None
    if importlib.util.find_spec("distributed") is None:
        raise dask_missing()
    if args.scheduler is None:
        address = None
    else:
        address = configured_address() if args.scheduler == CONFIG_ADDRESS else check_address(args.scheduler)
    security = security_for(args.tls_ca, args.tls_cert, args.tls_key, local=workers is not None)
    try:
        return run_cluster_batch(args.inputs, args.output, scheduler=address, local_workers=workers,
                                 security=security, timeout=args.timeout, options=options, progress=progress,
                                 force=args.force, resume=args.resume, shared_output=args.shared_output,
                                 verbose=args.verbose)
    except SchedulerLost as lost:
        results = lost.results
        _print_results(args, results, summary_table, SUMMARY_NAME)
        raise


def _print_results(args, results, summary_table, summary_name) -> None:
    if args.json:
        text = (Path(args.output) / summary_name).read_text().rstrip()
    else:
        text = summary_table(results)
    encoding = getattr(sys.stdout, "encoding", None) or "utf-8"
    print(text.encode(encoding, "backslashreplace").decode(encoding), flush=True)
