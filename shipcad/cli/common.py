"""What every subcommand shares: the parser class, argument types, exit codes,
progress, JSON and warnings on the right streams. Imports nothing of the stages."""
from __future__ import annotations

import argparse
import json
import math
import re
import sys

from ..errors import InputError


class HelpFormatter(argparse.HelpFormatter):
    """Every option's default in its help line, where the help does not already say
    it ("(default 95)"); flags (off unless given) and unset (None) defaults aside."""

    def _get_help_string(self, action):
        text = action.help or ""
        if not action.option_strings or "default" in text or not shows_default(action):
            return text
        return f"{text} (default {shown_default(action.default)})"


def shows_default(action) -> bool:
    """Whether an option has a default worth showing: set, and not a flag's off."""
    return action.default not in (None, argparse.SUPPRESS) and action.nargs != 0


def shown_default(value) -> str:
    """A default as the help shows it: 95.0 -> 95, 4000000 -> 4,000,000 (%-escaped for argparse)."""
    if isinstance(value, bool):
        text = str(value).lower()
    elif isinstance(value, float):
        text = f"{value:g}"
    elif isinstance(value, int):
        text = f"{value:,}"
    else:
        text = str(value)
    return text.replace("%", "%%")


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is bad input like any other: one line, exit 2, naming
    the option with its value ("--size 0 must be a positive number of mm"); the help
    shows every option's default (`HelpFormatter`)."""

    def __init__(self, *args, formatter_class=HelpFormatter, **kwargs):
        super().__init__(*args, formatter_class=formatter_class, **kwargs)

    def error(self, message):
        raise InputError(_option_first(message), self.prog)


class VersionAction(argparse.Action):
    """``--version``: the installed package's version, looked up only when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {package_version()}")
        parser.exit()


def package_version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("shipcad")
    except importlib.metadata.PackageNotFoundError:  # run from a source tree that is not installed
        from .. import __version__

        return __version__


def _option_first(message: str) -> str:
    """argparse's "argument --size: 0 must be..." -> "--size 0 must be..."."""
    match = re.match(r"argument (-[^:/\s]+)(?:/\S+)?: (.*)$", message)
    if not match:
        return message
    option, detail = match.groups()
    choice = re.match(r"invalid choice: '?([^' ]*)'? \(choose from (.*)\)$", detail)
    if choice:
        value, known = choice.groups()
        return f"{option} {value} is not one of {known.replace(chr(39), '')}"
    return f"{option} {detail}"


def add_common(p) -> None:
    loud = p.add_mutually_exclusive_group()
    loud.add_argument("-q", "--quiet", action="store_true", help="no progress bars or lines (warnings still go to stderr)")
    loud.add_argument("-v", "--verbose", action="store_true", help="every warning, not just the first ten")
    p.add_argument("--json", action="store_true", help="results on stdout as JSON (progress stays on stderr)")


# ---------------------------------------------------------------- argument types
def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text} is not a finite number")
    return value


def _positive(unit: str):
    def parse(text: str) -> float:
        value = _number(text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{text} must be a positive number of {unit}")
        return value

    return parse


positive_mm = _positive("mm")
positive_seconds = _positive("seconds")


def percentage(text: str) -> float:
    value = _number(text)
    if not 0 <= value <= 100:
        raise argparse.ArgumentTypeError(f"{text} must be between 0 and 100 (a share of quads in %)")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text.replace("_", "").replace(",", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} must be at least 1")
    return value


def add_tolerance(p, help_text: str = "modelling tolerance in mm (default 2)") -> None:
    # a plain float: the validation names a bad value (tolerance 0, nan) with the model's other settings
    p.add_argument("--tolerance", type=float, default=None, metavar="MM", help=help_text)


def add_max_elements(p) -> None:
    from mesher.budget import DEFAULT_MAX_ELEMENTS

    p.add_argument("--max-elements", type=positive_int, default=DEFAULT_MAX_ELEMENTS, metavar="N",
                   help=f"refuse a size that would make more elements than this (default {DEFAULT_MAX_ELEMENTS:,})")


def add_mesh_options(p, *, force: bool = True, jobs: bool = True) -> None:
    from mesher.backends import BACKENDS, DEFAULT_BACKEND

    from ..meshing import DEFAULT_TAU_MIN

    p.add_argument("--backend", choices=sorted(BACKENDS), default=DEFAULT_BACKEND,
                   help="meshing engine (docs/engines.md)")
    p.add_argument("--size", type=positive_mm, default=None, metavar="MM",
                   help="global target element size in mm (default: the manifest's target size, "
                        "from the dictionary's mesh hints or the repair's size rule)")
    p.add_argument("--tau-min", type=percentage, default=DEFAULT_TAU_MIN, metavar="PERCENT",
                   help="below this share of quads (%%) the full-quad mesh is written too (exit 3)")
    add_max_elements(p)
    from mesher.isolated import DEFAULT_MEMORY_LIMIT_MB

    p.add_argument("--mesh-timeout", type=positive_seconds, default=None, metavar="S",
                   help="seconds the meshing may take before it is stopped (default: no limit)")
    p.add_argument("--memory-limit", type=positive_int, default=DEFAULT_MEMORY_LIMIT_MB, metavar="MB",
                   help=f"address space of the meshing process (default {DEFAULT_MEMORY_LIMIT_MB:,} MB)")
    if jobs:
        p.add_argument("--jobs", dest="mesh_jobs", type=positive_int, default=None, metavar="N",
                       help="processes meshing face groups at once (default: the cores available; "
                            "the mesh is the same whatever N is)")
    if force:
        p.add_argument("--force", action="store_true", help="replace earlier results in the output folder")


def mesh_settings(args):
    """The typed mesh settings of parsed arguments (checked)."""
    from ..meshing import MeshSettings

    return MeshSettings(backend=args.backend, size=args.size, tau_min=args.tau_min,
                        max_elements=args.max_elements, timeout=args.mesh_timeout,
                        memory_limit_mb=args.memory_limit, jobs=getattr(args, "mesh_jobs", None)).check()


# ---------------------------------------------------------------- output streams
def progress_display(args):
    """The stages' progress on stderr (`shipcad.progress`): bars on a terminal, plain
    lines elsewhere, nothing with -q. A context manager giving the reporter (None with -q)."""
    from ..progress import open_progress

    return open_progress(sys.stderr, quiet=getattr(args, "quiet", False))


def print_warnings(args, warnings, where: str) -> None:
    """Diagnostics go to stderr: the first ten (with or without -q), all with -v."""
    shown = warnings if getattr(args, "verbose", False) else warnings[:10]
    for w in shown:
        print(f"warning: {w}", file=sys.stderr)
    if len(warnings) > len(shown):
        print(f"... {len(warnings) - len(shown)} more warnings in {where} (-v shows all)", file=sys.stderr)


def print_json(data) -> None:
    print(json.dumps(data, indent=1))


def repair_summary(report: dict, folder) -> str:
    out = report["counts"]["output"]
    return (f"{report['model']}: {out['faces']} faces, {out['edges']} edges, {out['vertices']} vertices; "
            f"area error {100 * report['area']['relative_error']:+.3f}%; {len(report['fixes'])} fixes, "
            f"{len(report['warnings'])} warnings; {report['timings_s']['total']:.2f} s -> {folder}")
