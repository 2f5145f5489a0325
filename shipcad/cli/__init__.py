"""The `shipcad` command: one subcommand per stage, one module per subcommand.

    validate  convert  repair  mesh  run  score  batch

Exit codes (`shipcad.exits`): 0 done, 2 bad input, 3 quality flag raised, 1 internal
failure or an output that cannot be written, 4 a batch model timed out, 130/143
interrupted by SIGINT/SIGTERM.

Each subcommand module has `add(subparsers)` and a function per command taking the
parsed arguments; it imports the stage it runs only when it runs (so `shipcad mesh`
never loads the geometry kernel, and `--help` is quick). Nothing here imports
anything that imports this package back.
"""
from __future__ import annotations

import sys

from ..exits import Terminated, guarded
from . import batch, convert, mesh, repair, score, validate
from .common import ArgumentParser, VersionAction

SUBCOMMANDS = (validate, convert, repair, mesh, score, batch)


def build_parser(command: str | None = None) -> ArgumentParser:
    """The parser; with `command`, only that subcommand gets its arguments (the others
    are listed with their help line: what `shipcad --help` shows), so that building it
    imports nothing the command does not use. An unknown or empty `command` lists all."""
    parser = ArgumentParser(prog="shipcad", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action=VersionAction, help="print the version of shipcad and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    for module in SUBCOMMANDS:
        names = getattr(module, "COMMANDS", None)
        if command is None or names is None or command in names:
            module.add(sub)
        else:
            for name, help_line in names.items():
                sub.add_parser(name, help=help_line)
    return parser


def requested_command(argv: list[str]) -> str:
    """The subcommand named on the command line ("" when none is: `shipcad --help`)."""
    for arg in argv:
        if not arg.startswith("-"):
            return arg
    return ""


def main(argv: list[str] | None = None) -> int:
    from mesher.resources import collect_rarely, small_numpy_pages

    collect_rarely()  # this process is the command's own
    small_numpy_pages()

    def dispatch() -> int:
        words = sys.argv[1:] if argv is None else list(argv)
        args = build_parser(requested_command(words)).parse_args(words)
        return args.func(args)

    return guarded(dispatch)


__all__ = ["SUBCOMMANDS", "Terminated", "build_parser", "main"]
