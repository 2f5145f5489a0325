"""The repaired CAD files re-read by tools we did not write: model x reader x format.

For each model (G1, W1 from ../shared/reference/ when there, and the fixtures) the
repair is run once; then geometry.brep, geometry.step, geometry.iges and geometry-shells.brep are read by
OCP, FreeCAD, plain gmsh (no manifest) and netgen. gmsh and netgen mesh each file at
the manifest's target size; the table gives the entities each reader saw, its
validity verdict, the free mesh edges against the BREP's under the same reader, the
cracks (free mesh edges with a node off the BREP's free edges: a junction lost) and
how many response points are not nodes.

    python bench/reread.py [--only G1,deck_panel] [--readers gmsh,ocp] [--folder DIR] [--json OUT]

`--folder DIR` re-reads folders already repaired (DIR/<model>/) instead of repairing.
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

from mesher import manifest as manifest_io  # noqa: E402
from shipcad.reread import READERS, available, reread  # noqa: E402

REFERENCE = ROOT.parent / "shared" / "reference"
MODELS = ("G1", "W1", "deck_panel", "double_bottom", "warped_patch")
FORMATS = ("brep", "step", "iges", "shells")
FILES = {"brep": "geometry.brep", "step": "geometry.step", "iges": "geometry.iges", "shells": "geometry-shells.brep"}


def source(name: str) -> Path | None:
    path = REFERENCE / f"{name}.json" if name in ("G1", "G2", "W1") else ROOT / "fixtures" / f"{name}.json"
    return path if path.exists() else None


def response_points(manifest) -> list[list[float]]:
    return [v.xyz for v in manifest.vertices if "response_point" in v.roles]


def measure(folder: Path, readers, formats) -> dict:
    manifest = manifest_io.read(folder / "manifest.json")
    points = response_points(manifest)
    size = manifest.sizes.target_size
    rows = {}
    for fmt in formats:
        path = folder / FILES[fmt]
        if not path.exists():
            continue
        for reader in readers:
            rows[f"{reader}/{fmt}"] = reread(reader, path, size, points, reference=folder / "geometry.brep")
    return {"manifest": {"faces": len(manifest.faces), "edges": len(manifest.edges),
                         "vertices": len(manifest.vertices), "response_points": len(points)},
            "rows": rows}


def print_table(name: str, result: dict) -> None:
    m = result["manifest"]
    print(f"\n{name}: BREP {m['faces']} faces, {m['edges']} edges, {m['vertices']} vertices, "
          f"{m['response_points']} response points")
    print(f"{'reader/format':16} {'faces':>6} {'edges':>6} {'verts':>6} {'shells':>6} {'valid':>6} "
          f"{'named':>6} {'free':>6} {'vs brep':>8} {'cracks':>6} {'pts lost':>8}")
    rows = result["rows"]
    for key, seen in rows.items():
        if "error" in seen:
            print(f"{key:16} error: {seen['error']}")
            continue
        reader = key.split("/")[0]
        brep = rows.get(f"{reader}/brep", {})
        free = seen.get("free_mesh_edges")
        diff = "" if free is None or "free_mesh_edges" not in brep else f"{free - brep['free_mesh_edges']:+d}"
        cells = [seen.get(k, "") for k in ("faces", "edges", "vertices", "shells", "valid", "named_faces")]
        cells = ["yes" if c is True else "NO" if c is False else c for c in cells]
        print(f"{key:16} " + " ".join(f"{str(c):>6}" for c in cells)
              + f" {str(free if free is not None else ''):>6} {diff:>8} {str(seen.get('cracks', '')):>6}"
              + f" {str(seen.get('points_missing', '')):>8}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma-separated model names")
    ap.add_argument("--readers", default=",".join(READERS))
    ap.add_argument("--formats", default=",".join(FORMATS))
    ap.add_argument("--folder", type=Path, help="re-read DIR/<model>/ instead of repairing")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args()
    names = args.only.split(",") if args.only else MODELS
    readers = [r for r in args.readers.split(",") if available(r)]
    formats = args.formats.split(",")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            if args.folder is not None:
                folder = args.folder / name
                if not folder.is_dir():
                    print(f"{name}: {folder} is not there, skipped")
                    continue
            else:
                src = source(name)
                if src is None:
                    print(f"{name}: input not found, skipped")
                    continue
                from shipcad.api import repair_file
                from shipcad.cad_export import write_extra_formats

                folder = Path(tmp) / name
                repair_file(src, folder, force=True)
                write_extra_formats(folder)
            results[name] = measure(folder, readers, formats)
            print_table(name, results[name])
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
