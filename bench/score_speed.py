"""How scoring grows with the model: `shipcad score` (metrics.score_file, webs from the
manifest) on the mesh files of finished runs and, with --product, the mesh stage's own
scoring (mesher.stage.score: quality, conformity, per plate, the manifest's checks, worst
elements) on the same mesh, meshed again in-process once.

    python bench/score_speed.py OUT/G1 OUT/grid-15x15 [OUT/grid-30x30] [--product] [--repeat 3]

Each figure is the median of --repeat runs; the last columns compare each model with the
first one given (elements and time, and their ratio: 1.0 is linear growth).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from metrics import WebSelection, score_file  # noqa: E402


def _median_time(fn, repeat: int):
    times, result = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def _webs(folder: Path) -> WebSelection:
    manifest = json.loads((folder / "manifest.json").read_text())
    groups = {f"plate:{s['id']}": f["web"]["web"] for f in manifest["faces"] if f.get("role") == "web_strip"
              for s in f.get("sources", []) if s.get("kind") == "plate"}
    return WebSelection(groups=groups, rule=manifest["sizes"].get("elements_across_web") or 4, source="manifest")


def measure(folder: Path, repeat: int, product: bool) -> dict:
    webs = _webs(folder)
    row = {"model": folder.name}
    for fmt in ("vtu", "msh"):
        row[f"score_{fmt}_s"], result = _median_time(lambda: score_file(folder / f"mesh.{fmt}", webs=webs), repeat)
        row["elements"] = result["quality"]["n_elements"]
        cs = result["web_cross_sections"]
        row["cross_sections"] = f"{cs['exact']}/{cs['cross_sections']}"
    if product:
        from mesher.run import mesh_folder
        from mesher.stage import read_manifest, score

        mesh, manifest = mesh_folder(folder).mesh, read_manifest(folder)
        row["stage_score_s"], scores = _median_time(lambda: score(mesh, manifest), repeat)
        product_cs = scores["web_cross_sections"]
        row["product_equals_score"] = all(product_cs[k] == cs[k] for k in product_cs)
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path, help="output folders of `shipcad run`")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--product", action="store_true", help="also time mesher.stage.score (meshes each model once)")
    p.add_argument("--json", type=Path, default=None, help="write the rows here")
    args = p.parse_args(argv)
    rows = [measure(folder, args.repeat, args.product) for folder in args.folders]
    timed = [k for k in ("score_vtu_s", "score_msh_s", "stage_score_s") if k in rows[0]]
    print(f"{'model':<16}{'elements':>10}  {'webs 4 across':>13}" + "".join(f"{k:>15}" for k in timed)
          + "  growth: elements, time (vtu), ratio")
    first = rows[0]
    for r in rows:
        grow_e = r["elements"] / first["elements"]
        grow_t = r["score_vtu_s"] / first["score_vtu_s"]
        print(f"{r['model']:<16}{r['elements']:>10}  {r['cross_sections']:>13}" + "".join(f"{r[k]:>15.3f}" for k in timed)
              + f"  {grow_e:6.2f}x {grow_t:6.2f}x {grow_t / grow_e:5.2f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
