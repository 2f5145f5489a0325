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

from ..exits import Terminated, guarded
from . import batch, convert, mesh, repair, score, validate
from .common import ArgumentParser

SUBCOMMANDS = (validate, convert, repair, mesh, score, batch)


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="shipcad", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    for module in SUBCOMMANDS:
        module.add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    def dispatch() -> int:
        args = build_parser().parse_args(argv)
        return args.func(args)

    return guarded(dispatch)


__all__ = ["SUBCOMMANDS", "Terminated", "build_parser", "main"]
