"""Exit codes, and running a command so that every ending is one of them.

    0 done · 1 internal failure (or an output that cannot be written) · 2 bad input ·
    3 quality flag raised · 4 a batch model timed out · 130 SIGINT · 143 SIGTERM

`guarded(call)` is how the CLI and the batch worker run: SIGTERM becomes an exception
(so `finally` blocks and staging folders clean up), and each failure is one line on
stderr, never a traceback.
"""
from __future__ import annotations

import signal
import sys
import threading
from typing import Callable

from .errors import InputError, ShipcadError

OK = 0
FAILURE = 1
BAD_INPUT = 2
QUALITY_FLAG = 3
TIMED_OUT = 4
INTERRUPTED = 130
TERMINATED = 143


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


def guarded(call: Callable[[], int]) -> int:
    """Run `call` and return its exit code, or the code of the way it failed."""
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return call()
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return BAD_INPUT
    except ShipcadError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return INTERRUPTED
    except Terminated:
        print("terminated", file=sys.stderr)
        return TERMINATED
    except Exception as exc:  # an internal failure: say what, not a traceback
        cause = _signal_behind(exc)
        if cause is not None:  # a signal arrived inside an extension module (e.g. while importing it)
            interrupted = isinstance(cause, KeyboardInterrupt)
            print("interrupted" if interrupted else "terminated", file=sys.stderr)
            return INTERRUPTED if interrupted else TERMINATED
        print(f"internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return FAILURE
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
