"""A Dask scheduler and two workers started by hand on loopback run a batch, with one
worker killed mid-run; then the local batch with as many processes runs the same inputs.

    python bench/cluster_by_hand.py OUT INPUT... [--kill MODEL_STEM]

Prints the wall time of both, each model's status, and whether every mesh, BREP, STEP
and manifest is byte-identical between the two. The worker running MODEL_STEM (default:
the first input) is SIGKILLed a few seconds after its model's child starts; its nanny
starts a new worker and the scheduler gives the task to a worker again.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
SAME_BYTES = ("geometry.brep", "geometry.step", "manifest.json", "mesh.msh", "mesh.vtu", "mesh.bdf", "mesh.inp")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child_running(marker: str, roots: list[psutil.Process]):
    for root in roots:
        for proc in root.children(recursive=True):
            try:
                cmd = proc.cmdline()
            except psutil.Error:
                continue
            if "shipcad.batch" in cmd and any(Path(a).stem == marker for a in cmd):
                return proc
    return None


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--kill", default=None, help="stem of the model whose worker is killed")
    ap.add_argument("--kill-after", type=float, default=5.0, help="seconds after its child starts")
    ap.add_argument("--second-worker-env", default=None,
                    help="a virtual environment (say, shipcad installed from its wheel) for the second worker")
    args = ap.parse_args()
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    victim = args.kill or Path(args.inputs[0]).stem
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SHIPCAD_TEST", "DASK_"))}
    # two workers on one host: each model meshes with the cores split as the local batch splits them
    worker_env = dict(env, SHIPCAD_MESH_JOBS=str(max(1, len(os.sched_getaffinity(0)) // 2)))
    logs = open(out / "dask.log", "w")
    scheduler = subprocess.Popen([BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], stdout=logs, stderr=logs, env=env, start_new_session=True)
    bins = [BIN, Path(args.second_worker_env) / "bin" if args.second_worker_env else BIN]
    workers = [subprocess.Popen([b / "dask", "worker", address, "--nthreads", "1", "--host", "127.0.0.1",
                                 "--no-dashboard", "--memory-limit", "0"], stdout=logs, stderr=logs, env=worker_env,
                                start_new_session=True, cwd=out) for b in bins]
    killed = None
    try:
        time.sleep(3)
        t = time.monotonic()
        batch = subprocess.Popen([sys.executable, "-m", "shipcad", "batch", *args.inputs, "-o", out / "cluster",
                                  "--scheduler", address, "-q"], cwd=ROOT, env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        roots = [psutil.Process(w.pid) for w in workers]
        seen = None
        worker_rss: dict = {}
        stems = [Path(i).stem for i in args.inputs]
        ran_in: dict = {}
        seen_children: set = set()
        while batch.poll() is None:
            if killed is None:
                child = child_running(victim, roots)
                if child is not None and seen is None:
                    seen = time.monotonic()
                if child is not None and time.monotonic() - seen >= args.kill_after:
                    worker = child.parent()
                    killed = (worker.pid, round(time.monotonic() - t, 1))
                    worker.send_signal(signal.SIGKILL)
            for stem in stems:  # which environment's worker runs each model (every attempt)
                child = child_running(stem, roots)
                if child is not None and child.pid not in seen_children:
                    try:
                        ran_in.setdefault(stem, []).append(str(Path(child.cmdline()[0]).parent.parent))
                        seen_children.add(child.pid)
                    except psutil.Error:
                        pass
            for w in roots:  # the workers' own processes (nanny + worker), without the models' children
                try:
                    tree = [w, *w.children(recursive=True)]
                    rss = sum(p.memory_info().rss for p in tree if "shipcad.batch" not in " ".join(p.cmdline())
                              and "mesher.worker" not in " ".join(p.cmdline()))
                    worker_rss[w.pid] = max(worker_rss.get(w.pid, 0), rss)
                except psutil.Error:
                    pass
            time.sleep(0.1)
        cluster_wall = time.monotonic() - t
        stdout, stderr = batch.communicate()
        cluster_code = batch.returncode
    finally:
        for proc in (*workers, scheduler):
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for proc in (*workers, scheduler):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
    print(stdout)
    if stderr.strip():
        print(stderr)
    t = time.monotonic()
    local = subprocess.run([sys.executable, "-m", "shipcad", "batch", *args.inputs, "-o", out / "local", "--jobs",
                            "2", "-q"], cwd=ROOT, env=env, capture_output=True, text=True)
    local_wall = time.monotonic() - t
    cluster_models = {m["model"]: m for m in json.loads((out / "cluster" / "batch-summary.json").read_text())["models"]}
    local_models = {m["model"]: m for m in json.loads((out / "local" / "batch-summary.json").read_text())["models"]}
    print(f"worker killed: pid {killed[0]} at {killed[1]} s, running {victim}" if killed else "no worker killed")
    print("dask worker + nanny RSS, MB (without the models' processes):",
          {pid: round(v / 2**20) for pid, v in worker_rss.items()})
    label = "dask, 2 workers by hand" + (", one killed mid-run" if killed else "")
    print(f"| run | exit | wall s |\n|---|---|---|\n| {label} | {cluster_code} | "
          f"{cluster_wall:.1f} |\n| local batch --jobs 2 | {local.returncode} | {local_wall:.1f} |")
    print("\n| model | cluster | local | cluster s | local s | worker | its environment | same bytes |\n"
          "|---|---|---|---|---|---|---|---|")
    for name, m in cluster_models.items():
        lm = local_models[name]
        same = all((out / "cluster" / name / f).read_bytes() == (out / "local" / name / f).read_bytes()
                   for f in SAME_BYTES) if m["status"] in ("ok", "flagged") else "-"
        print(f"| {name} | {m['status']} | {lm['status']} | {m['time_s']:.1f} | {lm['time_s']:.1f} | "
              f"{m['worker']} | {' then '.join(ran_in.get(name, ['?']))} | {same} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
