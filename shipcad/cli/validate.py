"""`shipcad validate INPUT`: read and check a dictionary; errors name the entity and field."""
from __future__ import annotations

from .common import add_common, add_max_elements, add_tolerance, print_json, print_warnings


COMMANDS = {
    "validate": "check an input dictionary",
}
"""Command name -> its one-line help (what `shipcad --help` lists without building the rest)."""


def add(sub) -> None:
    p = sub.add_parser("validate", help=COMMANDS["validate"])
    p.add_argument("input", help="a dictionary: our JSON/YAML schema or legacy pyREMAKEmsh JSON")
    add_tolerance(p)
    add_max_elements(p)
    add_common(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..api import load

    model, warnings = load(args.input, args.tolerance, max_elements=args.max_elements)
    counts = {"plates": len(model.plates), "rods": len(model.rods), "lines": len(model.lines),
              "response_points": len(model.response_points)}
    if args.json:
        print_json({"input": str(args.input), "valid": True, "counts": counts, "warnings": warnings})
        return 0
    print(f"{args.input}: valid ({counts['plates']} plates, {counts['rods']} rods, "
          f"{counts['lines']} lines, {counts['response_points']} response points)")
    print_warnings(args, warnings, "the report")
    return 0
