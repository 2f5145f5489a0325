"""Cross-check the Nastran writer with pyNastran's BDF reader (not a unit test).

pyNastran 1.4.1 needs numpy < 2, so it cannot share the project's environment.
This script therefore runs in two parts:

1. with the project's Python (default): writes a sample deck (the L-shaped test
   mesh of tests/test_export.py) or takes DECK from the command line, creates a
   separate virtualenv (default /tmp/pynastran-venv) with
   ``pip install pyNastran==1.4.1 'numpy<2'`` if it is not there yet, and runs
   itself there with ``--read DECK``;
2. ``--read DECK`` (inside that venv): reads DECK with ``pyNastran.bdf.bdf.BDF``,
   cross-references it and prints the card counts and a few checks.

    /work/venv/bin/python bench/check_bdf_pynastran.py [DECK] [--venv DIR]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYNASTRAN = "pyNastran==1.4.1"


def read_with_pynastran(deck: str) -> int:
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
    for eid, elem in model.elements.items():
        if elem.type in ("CQUAD4", "CTRIA3"):
            if elem.pid_ref.type != "PSHELL":
                problems.append(f"element {eid}: property {elem.pid} is {elem.pid_ref.type}")
        elif elem.type == "CBAR":
            v = elem.get_x_g0_defaults()
            axis = elem.nodes_ref[1].get_position() - elem.nodes_ref[0].get_position()
            if abs(sum(a * b for a, b in zip(v, axis))) > 1e-4 * sum(a * a for a in axis) ** 0.5:
                problems.append(f"CBAR {eid}: orientation not perpendicular")
    for pid, prop in model.properties.items():
        if prop.type == "PSHELL":
            print(f"  PSHELL {pid}: t={prop.t} mid1={prop.mid1} mid2={prop.mid2}")
        elif prop.type == "PBAR":
            print(f"  PBAR {pid}: A={prop.A} I1={prop.i1} I2={prop.i2} J={prop.j}")
    for mid, mat in model.materials.items():
        print(f"  MAT1 {mid}: E={mat.e} G={mat.g} nu={mat.nu} rho={mat.rho}")
    if problems:
        print("PROBLEMS:\n  " + "\n  ".join(problems))
        return 1
    print("OK")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("deck", nargs="?", help="a .bdf to check (default: write the test mesh)")
    ap.add_argument("--read", action="store_true", help="read DECK with pyNastran (inside its venv)")
    ap.add_argument("--venv", default="/tmp/pynastran-venv", help="where to create pyNastran's venv")
    args = ap.parse_args()
    if args.read:
        return read_with_pynastran(args.deck)

    deck = args.deck
    if deck is None:
        sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
        from mesher.export import write
        from test_export import build_mesh

        deck = str(Path(tempfile.mkdtemp(prefix="bdfcheck-")) / "l_shape.bdf")
        write(build_mesh(), deck)
        print("wrote", deck)
    venv = Path(args.venv)
    py = venv / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", PYNASTRAN, "numpy<2"], check=True)
    return subprocess.run([str(py), __file__, "--read", deck]).returncode


if __name__ == "__main__":
    sys.exit(main())
