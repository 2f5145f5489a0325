"""Where the general fuse by regions spends its time and memory (issue 10, items 2 and 4).

    python bench/fuse_profile.py IN.json [--per-region N] [--describe] [--whole-check] [--json OUT]

Builds the pieces once (the repair's snap and build steps), then runs the fuse as the
repair does and prints, for every fuse it makes (each cell's, the last one) and for
the validity check after it: wall and CPU seconds, the shapes it took, the seconds its
history took to read (`FuseHistory`), and the process's resident memory at its start,
its highest during it and at its end (sampled every 5 ms; a step's peak counts the
steps inside it). `--describe` also times the
description, which reads the fuse's history; `--whole-check` the analyzer on the whole
result, beside `fuse.is_valid`'s batches (run it first: its memory stays with the process).
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mesher.resources import rss_mb  # noqa: E402


class Sampler:
    def __init__(self):
        self.highest = 0.0
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._done.wait(0.005):
            self.highest = max(self.highest, rss_mb())

    def stop(self):
        self._done.set()
        self._thread.join()


ROWS: list[dict] = []
SAMPLER: Sampler | None = None


@contextmanager
def measured(name: str, **extra):
    start_rss = rss_mb()
    SAMPLER.highest = start_rss
    wall, cpu = time.perf_counter(), time.process_time()
    yield
    ROWS.append({"step": name, "wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu,
                 "rss_start_mb": start_rss, "rss_peak_mb": max(SAMPLER.highest, rss_mb()), "rss_end_mb": rss_mb(),
                 **extra})


def build(path: Path):
    """The model, as the repair's preparation leaves it, and its pieces."""
    from shipcad.api import load
    from shipcad.repair import pipeline
    from shipcad.repair.prepare import prepare

    model, _ = load(path)
    prepared = prepare(model)
    pieces, layouts, _, _ = pipeline.build_pieces(prepared.snapped, prepared.edge_vertices, aligned=prepared.layouts)
    return model, prepared.snapped, pieces, layouts


def main() -> None:
    global SAMPLER
    parser = argparse.ArgumentParser()
    parser.add_argument("input", type=Path)
    parser.add_argument("--per-region", type=int, default=None)
    parser.add_argument("--describe", action="store_true")
    parser.add_argument("--whole-check", action="store_true", help="also the analyzer on the whole result")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    from OCP.BRepCheck import BRepCheck_Analyzer

    from shipcad.repair import fuse as fuse_module
    from shipcad.repair import last_fuse, regions_apart

    SAMPLER = Sampler()
    with measured("build"):
        model, snapped, pieces, layouts = build(args.input)

    inner = fuse_module.general_fuse_shapes
    counter = {"n": 0}

    def timed_fuse(shapes, fuzzy, parallel=True, **options):
        counter["n"] += 1
        counter["history_s"] = 0.0
        with measured(f"fuse#{counter['n']}", shapes=len(shapes)):
            fused = inner(shapes, fuzzy, parallel, **options)
        ROWS[-1]["history_s"] = counter["history_s"]
        return fused

    history_init = fuse_module.FuseHistory.__init__

    def timed_history(self, builder, result, arguments):
        start = time.perf_counter()
        history_init(self, builder, result, arguments)
        counter["history_s"] += time.perf_counter() - start

    last_fuse.general_fuse_shapes = timed_fuse  # the last fuse of a fuse by regions
    regions_apart.general_fuse_shapes = timed_fuse  # its cells
    fuse_module.FuseHistory.__init__ = timed_history
    fuse_module.general_fuse_shapes = timed_fuse
    with measured("general_fuse (all)"):
        fused = fuse_module.general_fuse(pieces, snapped.tolerance, shapes_per_region=args.per_region)
    inside = [r for r in ROWS if r["step"].startswith("fuse#")]
    ROWS[-1]["rss_peak_mb"] = max([ROWS[-1]["rss_peak_mb"]] + [r["rss_peak_mb"] for r in inside])
    if args.whole_check:
        with measured("BRepCheck_Analyzer whole"):
            valid = BRepCheck_Analyzer(fused.result).IsValid()
    with measured("is_valid (by batches)"):
        valid = fuse_module.is_valid(fused.result)
    if args.describe:
        from shipcad.repair.describe import describe
        from shipcad.repair.pipeline import mesh_sizes

        fused.valid = valid
        with measured("describe"):
            describe(snapped, pieces, fused, layouts, mesh_sizes(snapped, layouts), input_model=model)
    SAMPLER.stop()
    print(f"{args.input.name}: {len(pieces)} pieces, info {fused.info}, valid {valid}, "
          f"max rss {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    cells = [r for r in ROWS if r["step"].startswith("fuse#")]
    print(f"{'step':22s} {'shapes':>6s} {'wall s':>7s} {'cpu s':>7s} {'hist s':>7s} {'rss0':>6s} {'peak':>6s} "
          f"{'end':>6s}")
    for r in ROWS:
        history = f"{r['history_s']:7.2f}" if "history_s" in r else ""
        print(f"{r['step']:22s} {r.get('shapes', ''):>6} {r['wall_s']:7.2f} {r['cpu_s']:7.2f} {history:>7s} "
              f"{r['rss_start_mb']:6.0f} {r['rss_peak_mb']:6.0f} {r['rss_end_mb']:6.0f}")
    if len(cells) > 1:
        first = cells[:-1]
        print(f"cells: {len(first)}, sum wall {sum(r['wall_s'] for r in first):.2f}, "
              f"sum cpu {sum(r['cpu_s'] for r in first):.2f}, their histories {sum(r['history_s'] for r in first):.2f}; "
              f"last fuse wall {cells[-1]['wall_s']:.2f} cpu {cells[-1]['cpu_s']:.2f}, "
              f"its history {cells[-1]['history_s']:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"info": fused.info, "rows": ROWS}, indent=1))


if __name__ == "__main__":
    main()
