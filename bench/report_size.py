"""report.html's size, writing time and load time in headless Chromium, on a saved mesh.

    python bench/report_size.py OUT_FOLDER [OUT_FOLDER...] [--browser]

Each folder is a `shipcad run` output (mesh.vtu, manifest.json, report.json and
repair-report.json). The mesh is read back from mesh.vtu (its groups from the
`source_id`, `kind` and `thickness` fields), so the report writer is timed alone,
without meshing again (a 30 x 30 grid run takes minutes). With --browser the page is
opened in headless Chromium (tests/test_report_html.py's driver) and the time until
the view's first frame is measured. The page is written to a temporary folder.
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

KINDS = {0: "plate", 1: "rod", 2: "line"}


def mesh_from_vtu(path: Path):
    import meshio

    from mesher.mesh import Group, ShellMesh

    m = meshio.read(path)
    blocks = {"quad": [], "triangle": [], "line": []}
    for block, sid, kind, thick in zip(m.cells, m.cell_data["source_id"], m.cell_data["kind"],
                                       m.cell_data["thickness"]):
        blocks[block.type].append((block.data, sid, kind, thick))
    groups: dict[tuple, int] = {}

    def group_of(sid, kind, thick):
        keys = [(KINDS.get(int(k), "other"), int(s), float(t) if KINDS.get(int(k)) == "plate" else None)
                for s, k, t in zip(sid, kind, thick)]
        return np.array([groups.setdefault(key, len(groups)) for key in keys], dtype=np.int64)

    def cells(kind, width):
        parts = blocks[kind]
        if not parts:
            return np.zeros((0, width), dtype=np.int64), np.zeros(0, dtype=np.int64)
        conn = np.concatenate([p[0] for p in parts]).astype(np.int64)
        return conn, np.concatenate([group_of(*p[1:]) for p in parts])

    quads, qg = cells("quad", 4)
    trias, tg = cells("triangle", 3)
    lines, lg = cells("line", 2)
    is_beam = np.array([k == 1 for p in blocks["line"] for k in p[2]], dtype=bool) if blocks["line"] else np.zeros(0, bool)
    point_id = m.point_data.get("point_id", np.full(len(m.points), -1))
    return ShellMesh(nodes=np.asarray(m.points, dtype=np.float64), quads=quads, trias=trias, beams=lines[is_beam],
                     groups=[Group(kind, ident, thick) for (kind, ident, thick) in groups],
                     quad_group=qg, tria_group=tg, beam_group=lg[is_beam],
                     point_nodes={int(p): int(i) for i, p in enumerate(point_id) if p >= 0})


INTERACTIONS = """(() => {
  const time = (f) => { const t = performance.now(); f(); return performance.now() - t; };
  const select = document.getElementById("colour-by");
  const recolour = time(() => { select.value = "eta"; select.dispatchEvent(new Event("change")); });
  const canvas = document.getElementById("view");
  window.shipcad.pickAt(canvas.width / 3, canvas.height / 3);  // the first also makes the id buffer and its shaders
  const pick = time(() => window.shipcad.pickAt(canvas.width / 2, canvas.height / 2));
  const row = document.querySelector("table.plates tbody tr");
  const show = time(() => row.click());
  return [recolour, pick, show];
})()"""
"""Milliseconds of a colour change (every element recoloured), a pick after the first (the id
buffer drawn under the pointer and read) and a plate shown from its table row (its elements gathered and drawn apart)."""


def main(argv: list[str]) -> int:
    from mesher import manifest as manifest_io
    from mesher.report import write_report

    browser = "--browser" in argv
    folders = [Path(a) for a in argv if a != "--browser"]
    print(f"{'model':14} {'elements':>9} {'write s':>8} {'size MB':>8} {'load s':>7} {'recolour s':>10} "
          f"{'pick s':>7} {'show plate s':>12}")
    for folder in folders:
        mesh = mesh_from_vtu(folder / "mesh.vtu")
        report = json.loads((folder / "report.json").read_text())
        manifest = manifest_io.read(folder / "manifest.json")
        repair = json.loads((folder / "repair-report.json").read_text()) if (folder / "repair-report.json").exists() else None
        with tempfile.TemporaryDirectory() as tmp:
            page = Path(tmp) / "report.html"
            t = time.perf_counter()
            write_report(mesh, report, page, manifest=manifest, repair=repair)
            seconds = time.perf_counter() - t
            size = page.stat().st_size / 1e6
            load = recolour = pick = show = "-"
            if browser:
                from test_report_html import Browser

                b = Browser(Path(tmp) / "profile")
                try:
                    t = time.perf_counter()
                    b.open(page)
                    b.wait_for("window.shipcad && (window.shipcad.ready || window.shipcad.error)", timeout=600)
                    load = f"{time.perf_counter() - t:.1f}"
                    if b.evaluate("window.shipcad.error"):
                        load += " (" + b.evaluate("window.shipcad.error") + ")"
                    recolour, pick, show = (f"{v / 1000:.2f}" for v in b.evaluate(INTERACTIONS))
                    problems = b.problems()
                finally:
                    b.close()
                if problems:
                    print("  problems:", problems[:3])
        print(f"{report.get('model', folder.name)[:14]:14} {mesh.n_shells:>9,} {seconds:>8.1f} {size:>8.1f} {load:>7} "
              f"{recolour:>10} {pick:>7} {show:>12}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
