"""Slivers and fuses per geometry: edges below the tolerance, fuse runs and fuse time from
the repair; worst angle and aspect ratio (with plate and face) and the paper's measures
from a gmsh-pp mesh.

    python bench/slivers.py [--only G1,W1] [--no-mesh] [--grid 15x15] [--json out.json]

G1, G2, W1 come from ../shared/reference/ (skipped when absent); then the fixtures
(fixtures/*.json), the generated fixtures of `fixtures.generators` and the grid.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fixtures import generators  # noqa: E402

REFERENCE = ROOT.parent / "shared" / "reference"
GENERATED = ("deck_panel_dirty", "double_bottom_dirty", "warped_patch_dirty")


def cases(grid: str, work: Path):
    for name in ("G1", "G2", "W1"):
        path = REFERENCE / f"{name}.json"
        if path.exists():
            yield name, path
    for path in sorted((ROOT / "fixtures").glob("*.json")):
        yield path.stem, path
    for name in GENERATED:
        path = work / f"gen_{name}.json"
        path.write_text(json.dumps(getattr(generators, name)()))
        yield f"gen_{name}", path
    if grid:
        bays, frames = (int(x) for x in grid.split("x"))
        path = work / f"grid_{grid}.json"
        path.write_text(json.dumps(generators.grid_structure(bays, frames)))
        yield f"grid_{grid}", path


def fuse_runs(report: dict) -> int:
    if "fuse" in report:
        return report["fuse"]["runs"]
    return 1 + sum(1 for w in report["warnings"] if "gave an invalid face" in w)


def measure(name: str, path: Path, work: Path, mesh: bool) -> dict:
    from shipcad.api import repair_file

    folder = work / name
    repaired = repair_file(path, folder, force=True)
    rep = repaired.report
    row = {"model": name, "short_edges": rep["short_edges"]["count"], "fuse_runs": fuse_runs(rep),
           "fuse_s": rep["timings_s"]["fuse"], "faces": rep["counts"]["output"]["faces"],
           "area_error": rep["area"]["relative_error"]}
    if not mesh:
        return row
    from mesher.stage import run_stage

    result = run_stage(folder)
    scores = result.report["scores"]
    q = scores["quality"]
    worst_angle = scores["worst_elements"]["by_angle"][0]
    worst_aspect = scores["worst_elements"]["by_aspect"][0]
    row.update({k: q[k] for k in ("eta_bar", "xi", "tau", "delta", "n_elements")})
    row.update({"min_angle": worst_angle["min_angle_deg"], "min_angle_at": _where(worst_angle),
                "max_aspect": worst_aspect["aspect_ratio"], "max_aspect_at": _where(worst_aspect)})
    return row


def _where(e: dict) -> str:
    return f"{e['kind']} {e['group']} face {e['face']} at ({', '.join(f'{c:.0f}' for c in e['centroid'])})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="")
    ap.add_argument("--grid", default="15x15")
    ap.add_argument("--no-mesh", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    only = {s for s in args.only.split(",") if s}
    work = Path(tempfile.mkdtemp(prefix="slivers-bench-"))
    rows = []
    hdr = (f"{'model':<26}{'short':>6}{'fuses':>6}{'fuse s':>8}{'min ang':>8}{'max AR':>8}"
           f"{'eta_bar':>8}{'xi':>6}{'tau':>6}{'delta':>6}{'|T|':>7}  worst by angle / by aspect")
    print(hdr, flush=True)
    for name, path in cases(args.grid, work):
        if only and name not in only:
            continue
        r = measure(name, path, work, not args.no_mesh)
        rows.append(r)
        if "eta_bar" in r:
            tail = (f"{r['min_angle']:>8.2f}{r['max_aspect']:>8.2f}{r['eta_bar']:>8.1f}{r['xi']:>6.1f}{r['tau']:>6.1f}"
                    f"{r['delta']:>6.2f}{r['n_elements']:>7}  {r['min_angle_at']} / {r['max_aspect_at']}")
        else:
            tail = ""
        print(f"{name:<26}{r['short_edges']:>6}{r['fuse_runs']:>6}{r['fuse_s']:>8.2f}{tail}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
