"""Mesh quality benchmark: repair (once) and mesh G1, G2, W1 (from ../shared/reference/,
skipped when absent) and the project's fixtures with every backend (and the full-quad
alternative; netgen only where netgen-mesher is installed), score with `metrics`, print a table beside the published figures and
write a JSON report.

    python bench/quality.py [--out bench/quality.json] [--only G1,deck_panel] [--size S]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import metrics  # noqa: E402
from metrics.measures import PAPER  # noqa: E402
from mesher import checks  # noqa: E402
from mesher import manifest as manifest_mod  # noqa: E402
from mesher.backends import BACKENDS  # noqa: E402
from mesher.engines.netgen import available as netgen_available  # noqa: E402
from mesher.fullquad import full_quad  # noqa: E402
from mesher.run import mesh_folder  # noqa: E402

REFERENCE = ROOT.parent / "shared" / "reference"
FIXTURES = ("deck_panel", "double_bottom", "warped_patch", "grid_4x4")

# (eta_bar, xi, tau, delta, |T|) from ../shared/reference/README.md
TABLE1 = {"G1": (93, 80, 96, 1.77, 11916), "G2": (91, 67, 90, 2.11, 6549), "W1": (91, 61, 89, 1.70, 5405)}
TABLE2 = {"G1": (86, 67, 99.8, 15.45, 19489), "G2": (78, 52, 99.9, 31.54, 13386), "W1": (82, 49, 99.5, 8.05, 10504)}
PYREMAKEMSH = {  # + whole-process wall time (s)
    "G1": (84.7, 40.4, 77.3, 7.72, 7151, 3.1),
    "G2": (81.4, 34.4, 72.5, 3.92, 5004, 2.5),
    "W1": (81.5, 28.1, 66.2, 2.64, 3907, 3.6),
}


def floor(name):
    t = TABLE1.get(name)
    if not t:
        return None
    return {"eta_bar": t[0] - 1, "xi": t[1] - 5, "tau": t[2] - 2, "delta": t[3] + 0.5, "n_elements": 1.5 * t[4]}


def stretch(name):
    t = TABLE1.get(name)
    if not t:
        return None
    return {"eta_bar": 94, "xi": 80, "tau": 97, "delta": 1.0, "n_elements": 1.3 * t[4]}


def _width(measure) -> int:
    return max(len(measure.label) + 2, 8 if measure.key == "n_elements" else 7)


def meets(q, goal) -> bool | None:
    if goal is None:
        return None
    return bool(q["eta_bar"] >= goal["eta_bar"] and q["xi"] >= goal["xi"] and q["tau"] >= goal["tau"]
                and q["delta"] <= goal["delta"] and q["n_elements"] <= goal["n_elements"])


def webs_check(mesh, man) -> dict:
    """The manifest's web rules (`mesher.checks`): strips one element across, triangles on
    webs, and what a surveyor counts, elements across along lines across each web (all
    lines, and the lines the quality flag reads: those crossing no opening's band)."""
    from mesher.stage import opening_band

    strips = checks.strips_one_across(mesh, man)
    return {"strips": strips, "web_trias": checks.triangles_on_webs(mesh, man),
            "cross_sections": checks.web_cross_sections(mesh, man),
            "cross_sections_outside": checks.web_cross_sections(mesh, man, band=opening_band(mesh, man))}


def score(mesh):
    q = metrics.quality_summary(mesh.nodes, mesh.quads, mesh.trias)
    c = metrics.check_conformity(mesh.nodes, mesh.quads, mesh.trias, beams=mesh.beams if len(mesh.beams) else None)
    return q, c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "bench" / "quality.json"))
    ap.add_argument("--only", default="")
    ap.add_argument("--size", type=float, default=None)
    ap.add_argument("--work", default=None, help="folder for the repaired models (default: a temporary one)")
    args = ap.parse_args(argv)
    from shipcad.api import repair_file  # bench scripts may use shipcad; the mesher never does

    inputs = [(n, REFERENCE / f"{n}.json") for n in TABLE1] + [(n, ROOT / "fixtures" / f"{n}.json") for n in FIXTURES]
    only = {s for s in args.only.split(",") if s}
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="mesher-bench-"))
    rows, report = [], {}
    for name, path in inputs:
        if only and name not in only:
            continue
        if not path.exists():
            print(f"skip {name}: {path} not found")
            continue
        folder = work / name
        t0 = time.perf_counter()
        repair_file(path, folder, force=True)
        t_repair = time.perf_counter() - t0
        man = manifest_mod.read(folder / "manifest.json")
        report[name] = {"repair_s": t_repair}
        for backend in BACKENDS:
            if backend == "netgen" and not netgen_available():
                print(f"skip {name} with netgen: netgen-mesher is not installed (pip install '.[netgen]')")
                continue
            t0 = time.perf_counter()
            res = mesh_folder(folder, backend=backend, size=args.size)
            t_mesh = time.perf_counter() - t0
            variants = [(backend, res.mesh, t_mesh)]
            if backend == "gmsh-pp":
                t0 = time.perf_counter()
                fq = full_quad(res.mesh)
                variants.append(("gmsh-pp+fullquad", fq, t_mesh + time.perf_counter() - t0))
            for label, mesh, t in variants:
                q, c = score(mesh)
                w = webs_check(mesh, man) if label != "gmsh-pp+fullquad" else None
                entry = {
                    "eta_bar": q["eta_bar"], "xi": q["xi"], "tau": q["tau"], "delta": q["delta"],
                    "n_elements": q["n_elements"], "hanging_nodes": c["hanging_nodes"],
                    "min_angle_deg": q["min_angle_deg"],
                    "max_aspect": max(q["max_quad_aspect"] or 0.0, q["max_tria_aspect"] or 0.0),
                    "duplicate_nodes": c["duplicate_nodes"], "webs": w,
                    "points_ok": not checks.response_points(mesh, man)["not_nodes"],
                    "mesh_s": t, "repair_s": t_repair, "size": res.stats.get("size"),
                    "floor": meets(q, floor(name)), "stretch": meets(q, stretch(name)),
                    "messages": res.messages, "stats": {k: v for k, v in res.stats.items() if k != "gmsh_options"},
                }
                report[name][label] = entry
                rows.append((name, label, entry))
    paper = "".join(f"{m.label:>{_width(m)}}" for m in PAPER)  # the measures as declared in metrics.measures
    hdr = f"{'model':<14}{'backend':<18}{paper}{'hang':>5}{'strips 1x':>11}{'4 across':>10}{'outside':>9}{'min ang':>8}{'max AR':>8}{'web tri':>8}{'pts':>5}{'mesh s':>8}{'rep s':>7}  floor/stretch"
    print(hdr)
    print("-" * len(hdr))
    for name, label, e in rows:
        w = e["webs"]
        ws = f"{w['strips']['one_across']}/{w['strips']['strips']}" if w else "-"
        cs = w["cross_sections"] if w else None
        wc = f"{cs['exact']}/{cs['cross_sections']}" if cs and cs["cross_sections"] else "-"
        co = w.get("cross_sections_outside") if w else None
        wo = f"{co['exact']}/{co['cross_sections']}" if co and co["cross_sections"] else "-"
        wt = str(w["web_trias"]) if w else "-"
        fs = "-" if e["floor"] is None else f"{'ok' if e['floor'] else 'NO'}/{'ok' if e['stretch'] else 'no'}"
        values = "".join(f"{m.format(e[m.key]):>{_width(m)}}" for m in PAPER)
        print(f"{name:<14}{label:<18}{values}{e['hanging_nodes']:>5}{ws:>11}{wc:>10}{wo:>9}{e['min_angle_deg']:>8.1f}{e['max_aspect']:>8.1f}{wt:>8}{'ok' if e['points_ok'] else 'NO':>5}"
              f"{e['mesh_s']:>8.1f}{e['repair_s']:>7.1f}  {fs}")
    print()
    print("published figures (eta_bar, xi, tau, delta, |T|):")
    for name in TABLE1:
        print(f"  {name}: Table 1 {TABLE1[name]}  Table 2 {TABLE2[name]}  pyREMAKEmsh {PYREMAKEMSH[name][:5]} in {PYREMAKEMSH[name][5]} s")
    out = Path(args.out)
    out.write_text(json.dumps(metrics.to_jsonable(report), indent=1) + "\n")
    print(f"report -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
