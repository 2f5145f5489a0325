"""The `shipcad` command: one subcommand per stage, one module per subcommand.

    validate  convert  repair  mesh  run  score  batch

Exit codes (`common`): 0 done, 2 bad input, 3 quality flag raised, 1 internal failure
or an output that cannot be written, 130/143 interrupted by SIGINT/SIGTERM.

Each subcommand module has `add(subparsers)` and a function per command taking the
parsed arguments; it imports the stage it runs only when it runs (so `shipcad mesh`
never loads the geometry kernel, and `--help` is quick). Nothing here imports
anything that imports this package back.
"""
from __future__ import annotations

import signal
import sys
import threading

from ..errors import InputError, ShipcadError
from . import batch, convert, mesh, repair, score, validate
from .common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_TERMINATED, ArgumentParser

SUBCOMMANDS = (validate, convert, repair, mesh, score, batch)


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="shipcad", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    for module in SUBCOMMANDS:
        module.add(sub)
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
        return EXIT_BAD_INPUT
    except ShipcadError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated:
        print("terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except Exception as exc:  # an internal failure: say what, not a traceback
        cause = _signal_behind(exc)
        if cause is not None:  # a signal arrived inside an extension module (e.g. while importing it)
            interrupted = isinstance(cause, KeyboardInterrupt)
            print("interrupted" if interrupted else "terminated", file=sys.stderr)
            return EXIT_INTERRUPTED if interrupted else EXIT_TERMINATED
        print(f"internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILURE", "SUBCOMMANDS", "Terminated", "build_parser", "main"]
