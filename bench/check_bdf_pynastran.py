"""Cross-check the Nastran writer with pyNastran's BDF reader (not a unit test).

pyNastran 1.4.1 needs numpy < 2, so it cannot share the project's environment.
This script therefore runs in two parts:

1. with the project's Python (default): meshes a sample model, the deck fixture
   with a tee, a bulb, an angle, a stiffener standing on top and a second material
   (`--l-shape`: the L-shaped test mesh of tests/test_export.py instead), or takes
   DECK from the command line; creates a separate virtualenv (default
   /tmp/pynastran-venv) with ``pip install pyNastran==1.4.1 'numpy<2'`` if it is not
   there yet, and runs itself there with ``--read DECK``;
2. ``--read DECK`` (inside that venv): reads DECK with ``pyNastran.bdf.bdf.BDF``,
   cross-references it, prints the card counts and checks, card by card:
   - shells: a PSHELL each;
   - profiles: a CBAR on a PBARL of type BAR, a CBEAM on a PBEAML of type T or L;
     the area pyNastran computes from the dimensions is the area of the profile
     (from the dimensions by hand here) and the one the deck's comment states;
   - orientation vectors: unit, perpendicular to the beam, along the normal of a
     shell the beam is an edge of (beams on plates);
   - offsets: WA = WB, perpendicular to the beam, along the orientation vector
     (against it for an L), as long as half the shell's thickness plus the height of
     the section's reference point (BAR: DIM2/2; T and L: DIM2 - DIM3/2);
   - every beam of one rod (one property) has its element z on the same side.

    /work/venv/bin/python bench/check_bdf_pynastran.py [DECK | --l-shape] [--venv DIR]
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYNASTRAN = "pyNastran==1.4.1"


def _dims(prop) -> list[float]:
    dim = prop.dim
    return [float(d) for d in (dim[0] if prop.type == "PBEAML" else dim)]


def _profile_area(kind: str, d: list[float]) -> float:
    if kind == "BAR":
        return d[0] * d[1]
    return d[0] * d[2] + (d[1] - d[2]) * d[3]  # T and L: flange DIM1 x DIM3, web (DIM2 - DIM3) x DIM4


def _reference_height(kind: str, d: list[float]) -> float:
    return d[1] / 2.0 if kind == "BAR" else d[1] - d[2] / 2.0


def read_with_pynastran(deck: str) -> int:
    import numpy as np
    from pyNastran.bdf.bdf import BDF  # only in the separate venv

    model = BDF(debug=False)
    model.read_bdf(deck, xref=True)
    counts = dict(sorted(model.card_count.items()))
    print("pyNastran", __import__("pyNastran").__version__, "read", deck)
    for name, n in counts.items():
        print(f"  {name:8s} {n}")
    print(f"  nodes={len(model.nodes)} elements={len(model.elements)} "
          f"plotels={len(model.plotels)} properties={len(model.properties)} materials={len(model.materials)}")
    problems = []
    stated = {}
    for pid, prop in model.properties.items():
        m = re.search(r"A ([0-9.eE+-]+), I1", prop.comment or "")
        if m:
            stated[pid] = float(m.group(1))
    shells_at: dict[tuple[int, int], list] = {}
    for eid, elem in model.elements.items():
        if elem.type in ("CQUAD4", "CTRIA3"):
            if elem.pid_ref.type != "PSHELL":
                problems.append(f"element {eid}: property {elem.pid} is {elem.pid_ref.type}")
            nids = list(elem.node_ids)
            for a, b in zip(nids, nids[1:] + nids[:1]):
                shells_at.setdefault((min(a, b), max(a, b)), []).append(elem)
    checked = {"CBAR": 0, "CBEAM": 0, "on a plate": 0, "offset": 0}
    z_side: dict[int, list] = {}
    for eid, elem in sorted(model.elements.items()):
        if elem.type not in ("CBAR", "CBEAM"):
            continue
        prop = elem.pid_ref
        kind = getattr(prop, "beam_type", None)
        wanted = {"CBAR": ("PBARL", ("BAR",)), "CBEAM": ("PBEAML", ("T", "L"))}[elem.type]
        if prop.type != wanted[0] or kind not in wanted[1]:
            problems.append(f"{elem.type} {eid}: property {prop.pid} is {prop.type} {kind}")
            continue
        checked[elem.type] += 1
        d = _dims(prop)
        area = _profile_area(kind, d)
        if abs(prop.Area() - area) > 1e-6 * area:
            problems.append(f"{elem.type} {eid}: pyNastran's area {prop.Area()} is not the profile's {area}")
        if prop.pid in stated and abs(stated[prop.pid] - area) > 1e-4 * area:
            problems.append(f"{elem.type} {eid}: the deck states A {stated[prop.pid]}, the dimensions give {area}")
        ga, gb = elem.nodes_ref
        axis = gb.get_position() - ga.get_position()
        axis = axis / np.linalg.norm(axis)
        v = np.asarray(elem.get_x_g0_defaults(), dtype=float)
        if abs(np.linalg.norm(v) - 1.0) > 1e-5 or abs(v @ axis) > 1e-5:
            problems.append(f"{elem.type} {eid}: orientation {v} not a unit vector perpendicular to the beam")
        z_side.setdefault(prop.pid, []).append(np.cross(axis, v))
        shells = shells_at.get((min(ga.nid, gb.nid), max(ga.nid, gb.nid)), [])
        wa, wb = np.asarray(elem.wa, dtype=float), np.asarray(elem.wb, dtype=float)
        if not shells:
            continue
        checked["on a plate"] += 1
        normals = [np.asarray(s.Normal(), dtype=float) for s in shells]
        if not any(abs(abs(n @ v) - 1.0) < 1e-5 for n in normals):
            problems.append(f"{elem.type} {eid}: orientation {v} along none of its shells' normals")
        if np.linalg.norm(wa - wb) > 1e-9:
            problems.append(f"{elem.type} {eid}: WA {wa} differs from WB {wb}")
        thickness = max(float(s.pid_ref.t) for s in shells)
        expected = min((float(s.pid_ref.t) / 2.0 + _reference_height(kind, d) for s in shells),
                       key=lambda e: abs(e - np.linalg.norm(wa)))
        along = (wa @ v) * (-1.0 if kind == "L" else 1.0)
        if abs(np.linalg.norm(wa) - expected) > 1e-4 * expected or abs(along - expected) > 1e-4 * expected:
            problems.append(f"{elem.type} {eid}: offset {wa} is not {expected} along the web (t {thickness})")
        else:
            checked["offset"] += 1
    for pid, sides in z_side.items():
        ref = sides[0]
        if any(float(np.asarray(s) @ ref) < 0 for s in sides):
            problems.append(f"property {pid}: its beams' element z point to both sides")
    for pid, prop in sorted(model.properties.items()):
        if prop.type == "PSHELL":
            print(f"  PSHELL {pid}: t={prop.t} mid1={prop.mid1} mid2={prop.mid2}")
        elif prop.type in ("PBARL", "PBEAML"):
            print(f"  {prop.type} {pid}: {prop.beam_type} dims={_dims(prop)} A={prop.Area():.6g} mid={prop.mid}")
    for mid, mat in model.materials.items():
        print(f"  MAT1 {mid}: E={mat.e} G={mat.g} nu={mat.nu} rho={mat.rho}")
    print("  checked: " + ", ".join(f"{k} {v}" for k, v in checked.items()))
    if problems:
        print("PROBLEMS:\n  " + "\n  ".join(problems[:50]))
        return 1
    print("OK")
    return 0


def sample_deck(folder: Path) -> str:
    """The deck fixture with every kind of profile, one stiffener on top, two materials."""
    sys.path[:0] = [str(ROOT)]
    from shipcad.api import run_file
    from shipcad.meshing import MeshSettings

    data = json.loads((ROOT / "fixtures" / "deck_panel.json").read_text())
    data["materials"] = [{"name": "aluminium", "E": 70000.0, "nu": 0.33, "rho": 2.7e-9}]
    profiles = {2: {"shape": "tee", "h": 200, "tw": 10, "bf": 100, "tf": 15},
                3: {"shape": "bulb", "h": 160, "tw": 9},
                4: {"shape": "angle", "h": 150, "tw": 9, "bf": 90, "tf": 12}}
    for rod in data["rods"]:
        rod.update({"profile": profiles[rod["id"]]} if rod["id"] in profiles else {"side": [0, 0, 1]})
    for plate in data["plates"]:
        if plate.get("kind") == "flange":
            plate["material"] = "aluminium"
    src = folder / "profiled_deck.json"
    src.write_text(json.dumps(data))
    run_file(src, folder / "profiled_deck", settings=MeshSettings(jobs=1), force=True)
    return str(folder / "profiled_deck" / "mesh.bdf")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("deck", nargs="?", help="a .bdf to check (default: mesh the profiled deck fixture)")
    ap.add_argument("--read", action="store_true", help="read DECK with pyNastran (inside its venv)")
    ap.add_argument("--l-shape", action="store_true", help="check the L-shaped test mesh instead")
    ap.add_argument("--venv", default="/tmp/pynastran-venv", help="where to create pyNastran's venv")
    args = ap.parse_args()
    if args.read:
        return read_with_pynastran(args.deck)

    deck = args.deck
    if deck is None:
        folder = Path(tempfile.mkdtemp(prefix="bdfcheck-"))
        if args.l_shape:
            sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
            from mesher.export import write
            from test_export import build_mesh

            deck = str(folder / "l_shape.bdf")
            write(build_mesh(), deck)
        else:
            deck = sample_deck(folder)
        print("wrote", deck)
    venv = Path(args.venv)
    py = venv / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", PYNASTRAN, "numpy<2"], check=True)
    return subprocess.run([str(py), __file__, "--read", deck]).returncode


if __name__ == "__main__":
    sys.exit(main())
