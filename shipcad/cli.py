"""The `shipcad` command: one subcommand per stage.

Exit codes: 0 done, 2 bad input, 3 quality flag raised, 1 internal failure.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from pathlib import Path

from .errors import InputError, ShipcadError


def print_warnings(args, warnings, where: str) -> None:
    """Diagnostics go to stderr: the first ten (with or without -q), all with -v."""
    shown = warnings if getattr(args, "verbose", False) else warnings[:10]
    for w in shown:
        print(f"warning: {w}", file=sys.stderr)
    if len(warnings) > len(shown):
        print(f"... {len(warnings) - len(shown)} more warnings in {where} (-v shows all)", file=sys.stderr)


def print_json(data) -> None:
    print(json.dumps(data, indent=1))


def _progress(args):
    if getattr(args, "quiet", False):
        return None
    return lambda message: print(f"  {message}", file=sys.stderr, flush=True)


def cmd_validate(args) -> int:
    from .api import load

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


CONVERT_FORMATS = {".json": "json", ".yaml": "yaml", ".yml": "yaml"}


def cmd_convert(args) -> int:
    from .outputs import write_json, write_text, writing
    from .readers import native, read

    out = Path(args.output)
    fmt = CONVERT_FORMATS.get(out.suffix.lower())
    if fmt is None:
        raise InputError(f"cannot tell the format from the suffix '{out.suffix}'; use .json, .yaml or .yml",
                         f"output {out}")
    if out.is_dir():
        raise InputError("is a folder; give a file name", f"output {out}")
    if out.exists() and Path(args.input).exists() and out.resolve() == Path(args.input).resolve():
        raise InputError("is the input file itself; give another name", f"output {out}")
    if out.exists() and not args.force:
        raise InputError("already exists; use --force to replace it", f"output {out}")
    if not out.parent.is_dir():
        raise InputError(f"folder {out.parent} does not exist", f"output {out}")
    model = read(args.input)
    data = native.to_dict(model)
    with writing(out.name, out.parent):
        if fmt == "yaml":
            import yaml

            write_text(out, yaml.safe_dump(data, sort_keys=False, allow_unicode=True))
        else:
            write_json(out, data)
    if args.json:
        print_json({"input": str(args.input), "output": str(out), "format": fmt, "plates": len(model.plates)})
    else:
        print(f"wrote {out} ({fmt}, {len(model.plates)} plates)")
    return 0


def cmd_repair(args) -> int:
    from .api import repair_file

    repaired = repair_file(args.input, args.output, args.tolerance, args.force, progress=_progress(args))
    if args.json:
        print_json(repaired.report)
        return 0
    print(repair_summary(repaired.report, args.output))
    print_warnings(args, repaired.report["warnings"], "repair-report.json")
    return 0


def repair_summary(report: dict, folder) -> str:
    out = report["counts"]["output"]
    return (f"{report['model']}: {out['faces']} faces, {out['edges']} edges, {out['vertices']} vertices; "
            f"area error {100 * report['area']['relative_error']:+.3f}%; {len(report['fixes'])} fixes, "
            f"{len(report['warnings'])} warnings; {report['timings_s']['total']:.2f} s -> {folder}")


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is bad input like any other: one line, exit 2."""

    def error(self, message):
        raise InputError(message, self.prog)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text} is not a finite number")
    return value


def positive_mm(text: str) -> float:
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be a positive number of mm")
    return value


def percentage(text: str) -> float:
    value = _number(text)
    if not 0 <= value <= 100:
        raise argparse.ArgumentTypeError(f"{text} must be between 0 and 100 (a share of quads in %)")
    return value


def positive_seconds(text: str) -> float:
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be a positive number of seconds")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text.replace("_", "").replace(",", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} must be at least 1")
    return value


def add_max_elements(p) -> None:
    from mesher.budget import DEFAULT_MAX_ELEMENTS

    p.add_argument("--max-elements", type=positive_int, default=DEFAULT_MAX_ELEMENTS,
                   help=f"refuse a size that would make more elements than this (default {DEFAULT_MAX_ELEMENTS:,})")


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="shipcad", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)

    def common(p):
        loud = p.add_mutually_exclusive_group()
        loud.add_argument("-q", "--quiet", action="store_true", help="no progress messages (warnings still go to stderr)")
        loud.add_argument("-v", "--verbose", action="store_true", help="every warning, not just the first ten")
        p.add_argument("--json", action="store_true", help="results on stdout as JSON")

    p = sub.add_parser("validate", help="check an input dictionary")
    p.add_argument("input")
    p.add_argument("--tolerance", type=float, default=None, help="modelling tolerance in mm (default 2)")
    add_max_elements(p)
    common(p)
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("convert", help="write an input (legacy or native) in the native schema")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True, help="OUT.json, OUT.yaml or OUT.yml (format from the suffix)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    common(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("repair", help="dictionary -> clean BREP, STEP, manifest and report")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--tolerance", type=float, default=None, help="modelling tolerance in mm (default 2)")
    p.add_argument("--force", action="store_true", help="replace earlier results in the output folder")
    common(p)
    p.set_defaults(func=cmd_repair)

    try:
        from .cli_mesh import add_mesh_commands
    except ImportError:  # pragma: no cover - the mesh stage is optional at import time
        pass
    else:
        add_mesh_commands(sub, common)
    from .cli_batch import add_batch_command
    add_batch_command(sub, common)
    return parser


class Terminated(BaseException):
    """Raised by the SIGTERM handler, so that `finally` blocks (temporary files) run."""


def _on_sigterm(signum, frame):
    raise Terminated()


def _signal_behind(exc: BaseException):
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, (Terminated, KeyboardInterrupt)):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def main(argv: list[str] | None = None) -> int:
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ShipcadError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("terminated", file=sys.stderr)
        return 143
    except Exception as exc:  # an internal failure: say what, not a traceback
        cause = _signal_behind(exc)
        if cause is not None:  # a signal arrived inside an extension module (e.g. while importing it)
            print("terminated" if isinstance(cause, Terminated) else "interrupted", file=sys.stderr)
            return 143 if isinstance(cause, Terminated) else 130
        print(f"internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
