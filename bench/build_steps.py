"""CPU seconds of the repair's build step, part by part, on two generated grids (issue 10 item 4).

    python bench/build_steps.py [--grids 15,30] [--runs 2]

The build (`pipeline.build_pieces`) is timed whole on one core and in its parts: web
layouts, the webs' alignment, the local split of the girders (webs with several openings,
as long as the model) and of the other webs, the other plates, the cuts across flanges;
then whole again as the repair runs it, the webs shared with a child (`build_apart`; in
wall seconds, since the child's CPU is not this process's). Each grid
is snapped once; the runs alternate between the grids, so that both see the same load,
and the least CPU time of the runs is printed, with the larger grid's over the smaller's
beside the growth of the model (its plates): a part growing faster is not linear.
"""
from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from fixtures.generators import grid_structure  # noqa: E402
from shipcad.readers import from_data  # noqa: E402
from shipcad.repair import alignment, pipeline, triangles, webs  # noqa: E402
from shipcad.repair.prepare import prepare  # noqa: E402


def snapped(n: int):
    """The grid's model as the repair's preparation leaves it, and its outlines' added vertices."""
    model = from_data(grid_structure(n, n), f"grid_{n}x{n}")
    prepared = prepare(model)
    return prepared.snapped, prepared.edge_vertices


def parts(model, vertices) -> dict[str, float]:
    spent: dict[str, float] = {}

    def timed(name, function, *args):
        start = time.process_time()
        out = function(*args)
        spent[name] = spent.get(name, 0.0) + time.process_time() - start
        return out

    n, tol = model.hints.elements_across_web, model.tolerance
    points = np.array([model.points[i].xyz for i in sorted(model.points)], dtype=float)
    sides = webs.crossing_segments(model)
    near_points, near_sides = webs.point_boxes(points), webs.segment_boxes(sides)
    laid = {}
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        if plate.kind == "web":
            corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
            laid[ident] = (webs.oriented_corners(corners)[0],
                           timed("web layouts", webs.web_layout, plate, corners, n, tol, points, sides,
                                 near_points, near_sides))
    aligned = timed("alignment", alignment.align, laid, tol, n)
    for ident in sorted(model.plates):
        plate = model.plates[ident]
        if plate.kind == "web":
            corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
            name = "girders' splits" if len(plate.openings) > 1 else "other webs' splits"
            timed(name, webs.web_pieces, plate, corners, 10.0, n, tol, aligned[ident])
        else:
            timed("other plates", pipeline.plate_pieces, model, plate, 10.0, vertices.get(ident, ()))
    timed("flange cuts", webs.flange_cuts, model, aligned)
    timed("triangle splits", triangles.triangle_splits, model)
    start = time.process_time()
    pipeline.build_pieces(model, vertices, apart=False)
    spent["build (whole)"] = time.process_time() - start
    start = time.perf_counter()  # wall time: the child's CPU is not this process's
    pipeline.build_pieces(model, vertices)
    spent["build, webs shared (wall)"] = time.perf_counter() - start
    return spent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grids", default="15,30")
    parser.add_argument("--runs", type=int, default=2)
    args = parser.parse_args(argv)
    sizes = [int(g) for g in args.grids.split(",")]
    models = {n: snapped(n) for n in sizes}
    runs: dict[int, list[dict]] = {n: [] for n in sizes}
    for _ in range(args.runs):
        for n in sizes:
            gc.collect()
            runs[n].append(parts(*models[n]))
    least = {n: {k: min(r[k] for r in runs[n]) for k in runs[n][0]} for n in sizes}
    header = "".join(f"{f'{n} x {n}':>10}" for n in sizes)
    growth = len(models[sizes[-1]][0].plates) / len(models[sizes[0]][0].plates)
    print(f"{'CPU s (least of ' + str(args.runs) + ')':<22}{header}{'ratio':>8}   (plates x{growth:.2f})")
    for name in least[sizes[0]]:
        values = [least[n].get(name, 0.0) for n in sizes]
        ratio = values[-1] / values[0] if values[0] else float("nan")
        print(f"{name:<22}" + "".join(f"{v:>10.3f}" for v in values) + f"{ratio:>8.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
