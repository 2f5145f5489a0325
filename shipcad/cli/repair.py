"""`shipcad repair INPUT -o DIR`: dictionary -> geometry.brep, geometry.step, manifest.json, repair-report.json."""
from __future__ import annotations

from .common import add_common, add_tolerance, print_json, print_warnings, progress_printer, repair_summary


def add(sub) -> None:
    p = sub.add_parser("repair", help="dictionary -> clean BREP, STEP, manifest and report")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True, help="output folder")
    add_tolerance(p)
    p.add_argument("--force", action="store_true", help="replace earlier results in the output folder")
    add_common(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..api import repair_file

    repaired = repair_file(args.input, args.output, args.tolerance, args.force, progress=progress_printer(args))
    if args.json:
        print_json(repaired.report)
        return 0
    print(repair_summary(repaired.report, args.output))
    print_warnings(args, repaired.report["warnings"], "repair-report.json")
    return 0
