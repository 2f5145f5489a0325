"""`shipcad repair INPUT -o DIR`: dictionary -> geometry.brep, geometry.step, manifest.json, repair-report.json."""
from __future__ import annotations

from .common import add_common, add_tolerance, print_json, print_warnings, progress_display, repair_summary


COMMANDS = {
    "repair": "dictionary -> clean BREP, STEP, manifest and report",
}
"""Command name -> its one-line help (what `shipcad --help` lists without building the rest)."""


def add(sub) -> None:
    p = sub.add_parser("repair", help=COMMANDS["repair"])
    p.add_argument("input", help="a dictionary: our JSON/YAML schema or legacy pyREMAKEmsh JSON")
    p.add_argument("-o", "--output", required=True, help="output folder")
    add_tolerance(p)
    p.add_argument("--force", action="store_true", help="replace earlier results in the output folder")
    add_common(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..api import repair_file

    with progress_display(args) as progress:
        repaired = repair_file(args.input, args.output, args.tolerance, args.force, progress=progress)
    if args.json:
        print_json(repaired.report)
        return 0
    print(repair_summary(repaired.report, args.output))
    print_warnings(args, repaired.report["warnings"], "repair-report.json")
    return 0
