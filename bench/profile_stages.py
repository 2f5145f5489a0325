"""Stage-by-stage times and cProfile of the pipeline on generated grids (issue 10 item 4).

    python bench/profile_stages.py 15 30 [--out DIR] [--no-mesh] [--profile] [--unprofiled mesh.engine]

Runs in this process, one stage after the other, on `grid_structure(n, n)`: reading,
the repair (its own sub-stages from `timings_s`), writing the BREP, STEP and manifest,
the BREP check the mesher does first, meshing (in this process, with the engine's own
time_* stages), scoring and each export. With --profile each stage of ours runs under
cProfile and its 25 costliest functions (cumulative) go to DIR/grid_N/<stage>.txt, to
find what grows faster than the model. Prints tables of the wall and CPU times, the
peak memory of each repair step and, for two grids, the ratio of the larger over the smaller beside the ratio of their plates.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


class Stages:
    """Times (and, with `profile`, cProfile reports) of named stages."""

    def __init__(self, folder: Path | None, unprofiled=()):
        self.folder = folder
        self.unprofiled = set(unprofiled)
        self.times: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    def run(self, name: str, function, *args, **kwargs):
        # CPU time, for the profile too: on a machine shared with other work, wall time
        # grows with the others' load, not only with the model
        profiler = cProfile.Profile(time.process_time) if self.folder and name not in self.unprofiled else None
        t, cpu = time.perf_counter(), time.process_time()
        if profiler:
            profiler.enable()
        try:
            return function(*args, **kwargs)
        finally:
            if profiler:
                profiler.disable()
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t
            self.cpu[name] = self.cpu.get(name, 0.0) + time.process_time() - cpu
            if profiler:
                text = io.StringIO()
                pstats.Stats(profiler, stream=text).sort_stats("cumulative").print_stats(25)
                (self.folder / f"{name}.txt").write_text(text.getvalue())
                profiler.dump_stats(str(self.folder / f"{name}.prof"))


def profile_grid(n: int, out: Path, mesh: bool, profile: bool, freeze: bool = True, unprofiled=()) -> dict:
    from fixtures.generators import grid_structure
    from mesher import export
    from mesher.backends import BACKENDS, MeshOptions
    from mesher.geometry_check import check_brep
    from mesher.stage import score
    from shipcad.api import load, write_repair_files
    from shipcad.repair import repair

    folder = out / f"grid_{n}"
    folder.mkdir(parents=True, exist_ok=True)
    stages = Stages(folder if profile else None, unprofiled)
    source = folder / "input.json"
    source.write_text(json.dumps(grid_structure(n, n)))
    model, _ = stages.run("load", load, source)
    repaired = stages.run("repair", repair, model)
    sub = {f"repair.{k}": v for k, v in repaired.report["timings_s"].items() if k != "total"}
    steps = repaired.report.get("resources", {})  # the repair's own steps: CPU and peak memory
    sub_cpu = {k: v["cpu_seconds"] for k, v in steps.items() if "cpu_seconds" in v}
    peaks = {k: v["stage_peak_rss_mb"] for k, v in steps.items() if "stage_peak_rss_mb" in v}
    stages.run("write_repair", write_repair_files, repaired, folder)
    from mesher import manifest as manifest_io

    manifest = manifest_io.read(folder / "manifest.json")
    if freeze:  # as `shipcad run` does once the manifest is read (mesher.resources.freeze_long_lived)
        from mesher.resources import freeze_long_lived, return_free_memory

        freeze_long_lived()
        return_free_memory()
    brep = folder / "geometry.brep"
    stages.run("mesh.check", check_brep, brep, manifest)
    engine = {}
    if mesh:
        result = stages.run("mesh.engine", BACKENDS["gmsh-pp"], brep, manifest, MeshOptions())
        engine = {f"mesh.{k[5:]}": v for k, v in result.stats.items() if k.startswith("time_")
                  and isinstance(v, (int, float))}
        stages.run("score", score, result.mesh, manifest)
        for ext in export.WRITERS:
            stages.run(f"export.{ext}", export.write, result.mesh, folder / f"mesh.{ext}")
    return {"grid": n, "plates": len(model.plates), "faces": len(manifest.faces),
            "elements": None if not mesh else int(len(result.mesh.quads) + len(result.mesh.trias)),
            "times": {**stages.times, **sub, **engine}, "cpu": {**stages.cpu, **sub_cpu}, "peak_mb": peaks,
            "load_average": [round(x, 2) for x in __import__("os").getloadavg()]}


def table(rows: list[dict], key: str = "times") -> str:
    names = []
    for row in rows:
        names += [k for k in row[key] if k not in names]
    head = f"{'stage':<22}" + "".join(f"{'grid ' + str(r['grid']):>12}" for r in rows)
    if len(rows) == 2:
        head += f"{'ratio':>8}"
    lines = [head]
    for name in names:
        values = [r[key].get(name) for r in rows]
        line = f"{name:<22}" + "".join(f"{v:>12.2f}" if v is not None else f"{'-':>12}" for v in values)
        if len(rows) == 2 and values[0] and values[1] is not None and values[0] >= 0.05:
            line += f"{values[1] / values[0]:>8.2f}"
        lines.append(line)
    counts = ("plates", "faces", "elements")
    for key in counts:
        values = [r.get(key) for r in rows]
        line = f"{key:<22}" + "".join(f"{v:>12}" if v is not None else f"{'-':>12}" for v in values)
        if len(rows) == 2 and values[0] and values[1]:
            line += f"{values[1] / values[0]:>8.2f}"
        lines.append(line)
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("grids", nargs="+", type=int)
    parser.add_argument("--out", type=Path, default=None, help="where the folders and profiles go")
    parser.add_argument("--no-mesh", action="store_true", help="stop after the BREP check")
    parser.add_argument("--profile", action="store_true", help="cProfile each stage")
    parser.add_argument("--unprofiled", default="", help="stages timed but not profiled (e.g. mesh.engine)")
    parser.add_argument("--no-freeze", action="store_true", help="leave the garbage collector as a library caller has it")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="profile-stages-"))
    rows = []
    for n in args.grids:
        rows.append(profile_grid(n, out, not args.no_mesh, args.profile, not args.no_freeze,
                                 [name for name in args.unprofiled.split(",") if name]))
        print(f"grid {n} done: {sum(v for k, v in rows[-1]['times'].items() if '.' not in k or k.startswith(('mesh.check', 'mesh.engine', 'export.'))):.1f} s",
              file=sys.stderr, flush=True)
    print("wall seconds")
    print(table(rows))
    print("CPU seconds of this process (the meshing engine's included: it runs here)")
    print(table(rows, "cpu"))
    print("peak MB of this process during each step of the repair (repair-report.json resources)")
    print(table(rows, "peak_mb"))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
