"""The BREP check and gmsh's import of the same file, one after the other or side by side.

    python bench/check_beside.py FOLDER... [--repeat 3]

FOLDER: a repaired folder (geometry.brep + manifest.json). Each way runs in a fresh
process, the two alternately, `--repeat` times; the table gives the medians of wall and
CPU seconds from the check's start to gmsh's model ready for the engine:

- after: `check_brep(keep_gmsh_model=True)`, the meshing process's way: gmsh reads the
  file while a thread measures its text and compares it with the manifest, and the
  engine takes that model over (`mesher/beside.py`);
- before: the same steps one after the other, as the meshing process took them before:
  the text read and measured, gmsh reading the file only for what the text cannot
  measure (that model left to the engine), the comparison, then the engine's import
  (`session.import_brep`: its own reading where the check did not need gmsh).

The gain is the walk's time where a core is free; on a machine whose cores are busy
with other work there is none to be had.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ONE = r"""
import json, sys, time
from pathlib import Path
import mesher.engines.gmsh  # noqa: F401  (the meshing process loads it ahead of its job)
from mesher import manifest as manifest_mod
from mesher.engines.gmsh.session import Session, import_brep
from mesher.brep_text import read_text
from mesher.geometry_check import (check_brep, checked_valid_by_writer, compare_with_manifest, measure_without_occ,
                                   position_tolerance)

folder, beside = Path(sys.argv[1]), sys.argv[2] == "after"
brep = folder / "geometry.brep"
manifest = manifest_mod.read(folder / "manifest.json")
wall, cpu = time.perf_counter(), time.process_time()
if beside:
    check_brep(brep, manifest, keep_gmsh_model=True)
else:
    text = read_text(brep)
    assert checked_valid_by_writer(text, manifest), "a folder whose manifest records the BREP's digest"
    faces, edges, vertices, edges_of_face, _ = measure_without_occ(text, brep, True, position_tolerance(manifest))
    compare_with_manifest(faces, edges, vertices, edges_of_face, manifest, brep.name)
with Session():
    import_brep(folder / "geometry.brep")
    print(json.dumps({"wall": time.perf_counter() - wall, "cpu": time.process_time() - cpu}))
"""


def once(folder: Path, way: str) -> dict:
    out = subprocess.run([sys.executable, "-c", ONE, str(folder), way], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    print(f"{'model':24s} {'before wall/CPU s':>18s} {'after wall/CPU s':>18s}")
    for folder in args.folders:
        runs: dict[str, list[dict]] = {"before": [], "after": []}
        for _ in range(args.repeat):
            for way in runs:
                runs[way].append(once(folder, way))
        cells = [f"{statistics.median(r['wall'] for r in rs):.2f}/{statistics.median(r['cpu'] for r in rs):.2f}"
                 for rs in runs.values()]
        print(f"{folder.name:24s} {cells[0]:>18s} {cells[1]:>18s}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
