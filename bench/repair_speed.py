"""Repair stage figures: faces, area error, fixes, repair and fuse time, peak memory.

    python bench/repair_speed.py [--runs 3] [--grid 30x30] [--json out.json]
    python bench/repair_speed.py --steps 15x15,30x30 [--json out.json]

With `--steps`, each grid is repaired by `shipcad repair` (the child process a user
runs) and every step's wall and CPU seconds and highest memory are printed from its
repair-report.json (the repair's steps, then writing geometry.brep, geometry.step and
manifest.json), with each step's growth from one grid to the next beside the growth
of the model (its plates): a step that grows faster than the model is not linear.

Runs on the reference geometries in ../shared/reference/ (skipped when absent), our
fixtures and one large generated grid structure; prints medians of --runs runs. The
peak memory is this process's highest during the fuse and during the whole repair
(`resources` of the repair report: the process runs the models one after the other,
so a model's figure is at least the largest before it).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fixtures.generators import grid_structure  # noqa: E402
from shipcad.api import load  # noqa: E402
from shipcad.repair import repair  # noqa: E402

REFERENCE = ROOT.parent / "shared" / "reference"


def cases(grid: str):
    for name in ("G1", "G2", "W1"):
        path = REFERENCE / f"{name}.json"
        if path.exists():
            yield name, path
    for name in ("deck_panel", "double_bottom", "warped_patch", "grid_4x4"):
        yield name, ROOT / "fixtures" / f"{name}.json"
    bays, frames = (int(x) for x in grid.split("x"))
    tmp = Path(tempfile.mkdtemp()) / f"grid_{grid}.json"
    tmp.write_text(json.dumps(grid_structure(bays, frames)))
    yield f"grid_{grid}", tmp


STEPS = ("repair.snap", "repair.build", "repair.fuse", "repair.describe", "repair.sharp_corners", "repair",
         "write.geometry.brep", "write.geometry.step", "write.manifest.json", "STEP again (cpu)")


def grid_file(grid: str, folder: Path) -> Path:
    bays, frames = (int(x) for x in grid.split("x"))
    path = folder / f"grid_{grid}.json"
    path.write_text(json.dumps(grid_structure(bays, frames)))
    return path


def step_costs(grid: str) -> dict:
    """`shipcad repair` of the grid in a fresh process: its plates and each step's
    seconds, CPU seconds and peak memory (MB) from the repair report's `resources`."""
    import subprocess

    folder = Path(tempfile.mkdtemp())
    source = grid_file(grid, folder)
    subprocess.run([sys.executable, "-m", "shipcad", "repair", str(source), "-o", str(folder / "out"), "-q"],
                   check=True, cwd=folder)
    report = json.loads((folder / "out" / "repair-report.json").read_text())
    costs = report["resources"]
    steps = {name: {"seconds": costs[name]["seconds"], "cpu_seconds": costs[name].get("cpu_seconds"),
                    "peak_mb": costs[name].get("stage_peak_rss_mb", costs[name]["peak_rss_mb"])}
             for name in STEPS if name in costs}
    steps["STEP again (cpu)"] = {**step_cpu(str(folder / "out")), "peak_mb": float("nan")}
    return {"grid": grid, "plates": report["counts"]["input"]["plates"], "steps": steps, "folder": str(folder / "out")}


STEP_CPU = """
import json, sys, time
from pathlib import Path
from OCP.BRep import BRep_Builder
from OCP.BRepTools import BRepTools
from OCP.TopoDS import TopoDS_Shape
from mesher import manifest as manifest_io
from shipcad.outputs import write_step
folder = Path(sys.argv[1])
manifest = manifest_io.read(folder / "manifest.json")
shape = TopoDS_Shape()
BRepTools.Read_s(shape, str(folder / "geometry.brep"), BRep_Builder())
wall, cpu = time.perf_counter(), time.process_time()
write_step(folder / "again.step", shape, manifest, manifest.tolerance)
print(json.dumps({"seconds": time.perf_counter() - wall, "cpu_seconds": time.process_time() - cpu}))
"""


def step_cpu(folder: str) -> dict:
    """The STEP written again from the folder's BREP in a fresh process, with its CPU time
    (the report gives the write's wall time only, which a busy machine inflates)."""
    import subprocess

    done = subprocess.run([sys.executable, "-c", STEP_CPU, folder], check=True, capture_output=True, text=True,
                          cwd=folder)
    return json.loads(done.stdout.strip().splitlines()[-1])


def print_steps(rows: list[dict]) -> None:
    header = f"{'step':<22}" + "".join(f"{r['grid'] + ' s':>11}{'cpu s':>8}{'MB':>7}" for r in rows)
    header += "".join(f"{'growth ' + a['grid'] + '->' + b['grid']:>24}" for a, b in zip(rows, rows[1:]))
    print(header)
    print("-" * len(header))
    for name in STEPS:
        line = f"{name:<22}"
        for r in rows:
            cost = r["steps"].get(name, {})
            cpu = cost.get("cpu_seconds")
            line += f"{cost.get('seconds', float('nan')):>11.2f}{'' if cpu is None else f'{cpu:.2f}':>8}" \
                    f"{cost.get('peak_mb', float('nan')):>7.0f}"
        for a, b in zip(rows, rows[1:]):  # CPU where both have it: a busy machine inflates wall times
            first, then = a["steps"].get(name, {}), b["steps"].get(name, {})
            key = "cpu_seconds" if first.get("cpu_seconds") and then.get("cpu_seconds") else "seconds"
            before, after = first.get(key), then.get(key)
            line += f"{after / before if before and after else float('nan'):>23.1f}x"
        print(line)
    for a, b in zip(rows, rows[1:]):
        print(f"model growth {a['grid']} -> {b['grid']}: {b['plates'] / a['plates']:.2f}x the plates")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--grid", default="30x30")
    parser.add_argument("--steps", default=None, help="grids, e.g. 15x15,30x30: each step's cost and growth")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.steps:
        rows = [step_costs(grid) for grid in args.steps.split(",")]
        print_steps(rows)
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1))
        return 0
    rows = []
    header = f"{'model':<16}{'plates':>7}{'faces':>8}{'area err %':>12}{'fixes':>7}{'warn':>6}" \
             f"{'repair s':>10}{'fuse s':>9}{'fuse share':>11}{'fuse MB':>9}{'peak MB':>9}{'regions':>9}"
    print(header)
    print("-" * len(header))
    for name, path in cases(args.grid):
        model, _ = load(path)
        runs = []
        for _ in range(args.runs if not name.startswith("grid_") else 1):
            t = time.perf_counter()
            r = repair(model)
            wall = time.perf_counter() - t
            runs.append((wall, r.report["timings_s"]["fuse"], r))
        wall = statistics.median(x[0] for x in runs)
        fuse = statistics.median(x[1] for x in runs)
        report = runs[-1][2].report
        row = {
            "model": name, "plates": len(model.plates), "faces": report["counts"]["output"]["faces"],
            "area_error_pct": 100 * report["area"]["relative_error"], "fixes": len(report["fixes"]),
            "warnings": len(report["warnings"]), "repair_s": wall, "fuse_s": fuse,
            "timings_s": report["timings_s"],
            "fuse_peak_mb": report["resources"]["repair.fuse"]["stage_peak_rss_mb"],
            "peak_mb": max(step["stage_peak_rss_mb"] for step in report["resources"].values()),
            "regions": report["fuse"].get("regions"),
        }
        rows.append(row)
        print(f"{name:<16}{row['plates']:>7}{row['faces']:>8}{row['area_error_pct']:>12.4f}{row['fixes']:>7}"
              f"{row['warnings']:>6}{wall:>10.2f}{fuse:>9.2f}{fuse / wall:>11.0%}{row['fuse_peak_mb']:>9.0f}"
              f"{row['peak_mb']:>9.0f}{'x'.join(map(str, row['regions'] or [1, 1])):>9}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
