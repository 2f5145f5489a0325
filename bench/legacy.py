"""A model written as the legacy pyREMAKEmsh JSON (docs/legacy.md, "Mapping back and
forth"), so that the predecessor can be timed on models that exist only in our schema
(`bench/predecessor.py --only grid_30x30`).

    python bench/legacy.py IN.json OUT.json

- a plate that is not a web: a `Surfaces` entry under its id; with openings, also a
  `SurfacesWithHoles` entry (`noneWebFlange` "Flange" for a flange, else null) holding them;
- a web: its 4 uniform strips (corner 0 -> 3 and 1 -> 2 cut in quarters, on new points)
  in `Surfaces` and `WebSurfaces` under new ids; with openings, a `SurfacesWithHoles`
  entry ("Web") under the web's id with its corners, thickness and openings;
- rods `Stiffeners`, lines `Edges`, response points `PointsForResponse`, the mesh
  hints' sizes `MeshMinSize` / `MeshMaxSize`, and the webs' strip heights
  `DistancesForMeshSize` (the predecessor sizes its elements from them).

Our legacy reader puts the strips back together, so the file reads back as the same
plates (tests/test_bench_legacy.py), but for one thing the format cannot say: a flange
without openings (legacy files mark a flange only in `SurfacesWithHoles`, whose entries
the predecessor cuts holes in) reads back as a regular plate.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from shipcad.errors import ShipcadError  # noqa: E402
from shipcad.model import Model  # noqa: E402

STRIPS = 4
"""The legacy format always splits a web into this many strips."""


class LegacyError(ValueError):
    """A model that the legacy format cannot hold."""


def to_legacy(model: Model) -> dict:
    points = {ident: [float(c) for c in p.xyz] for ident, p in sorted(model.points.items())}
    next_point = max(points, default=-1) + 1
    next_strip = max(model.plates, default=-1) + 1
    surfaces, web_strips, with_holes, strip_heights = {}, {}, {}, set()

    def new_point(xyz: np.ndarray) -> int:
        nonlocal next_point
        points[next_point] = [float(c) for c in xyz]
        next_point += 1
        return next_point - 1

    for plate in sorted(model.plates.values(), key=lambda p: p.id):
        corners = [int(c) for c in plate.corners]
        if plate.kind == "web":
            if len(corners) != 4:
                raise LegacyError(f"plate {plate.id}: a web of {len(corners)} corners has no legacy strips")
            c0, c1, c2, c3 = (np.array(model.points[c].xyz, dtype=float) for c in corners)
            if np.linalg.norm(c1 - c0) < np.linalg.norm(c3 - c0):  # the strips run along the web's length: 0 -> 1
                if plate.openings:
                    raise LegacyError(f"plate {plate.id}: a web with openings must run along corner 0 -> 1 "
                                      "(the legacy frame of its holes)")
                corners = corners[1:] + corners[:1]
                c0, c1, c2, c3 = c1, c2, c3, c0
            left = [corners[0], *(new_point(c0 + (c3 - c0) * k / STRIPS) for k in range(1, STRIPS)), corners[3]]
            right = [corners[1], *(new_point(c1 + (c2 - c1) * k / STRIPS) for k in range(1, STRIPS)), corners[2]]
            for k in range(STRIPS):
                surfaces[next_strip] = web_strips[next_strip] = [left[k], right[k], right[k + 1], left[k + 1]]
                next_strip += 1
            strip_heights.add(round(float(np.linalg.norm(c3 - c0)) / STRIPS, 6))
        else:
            surfaces[plate.id] = corners
        if plate.openings:
            if len(corners) != 4:
                raise LegacyError(f"plate {plate.id}: openings need 4 corners in the legacy format")
            with_holes[plate.id] = {
                "id": plate.id, "thickness": plate.thickness if plate.thickness is not None else 10.0,
                "noneWebFlange": {"web": "Web", "flange": "Flange"}.get(plate.kind), "nodesId": corners,
                "holes": [{"x": o.x, "y": o.y, "phi": o.phi, "a": o.a, "b": o.b, "r": o.r} for o in plate.openings]}
    hints = model.hints
    return {
        "Points": {str(k): v for k, v in points.items()},
        "Edges": {str(k): list(line.points) for k, line in sorted(model.lines.items())},
        "Stiffeners": {str(k): list(rod.points) for k, rod in sorted(model.rods.items())},
        "Surfaces": {str(k): v for k, v in surfaces.items()},
        "WebSurfaces": {str(k): v for k, v in web_strips.items()},
        "SurfacesWithHoles": {str(k): v for k, v in with_holes.items()},
        "PointsForResponse": {str(k): list(p.xyz) for k, p in sorted(model.response_points.items())},
        **({"MeshMinSize": hints.min_size} if hints.min_size is not None else {}),
        **({"MeshMaxSize": hints.max_size} if hints.max_size is not None else {}),
        "DistancesForMeshSize": sorted(strip_heights),
    }


def write_legacy(source: Path, target: Path) -> Path:
    """`source` (any dictionary we read) written as legacy JSON to `target`."""
    from shipcad import api

    model, _ = api.load(source)
    partial = target.with_name(target.name + ".partial")
    partial.write_text(json.dumps(to_legacy(model)))
    partial.replace(target)  # never a half-written file under the target's name
    return target


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python bench/legacy.py IN.json OUT.json", file=sys.stderr)
        return 2
    try:
        write_legacy(Path(argv[0]), Path(argv[1]))
    except (LegacyError, ShipcadError, OSError) as exc:
        print(f"bench/legacy.py: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
