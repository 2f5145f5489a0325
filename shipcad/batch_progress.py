"""The batch's progress on stderr: models done, running and failed, with the time left.

On a terminal one status line is rewritten in place (at most twice a second), with a
line per model as it ends above it; otherwise plain lines, one per model and one
status line whenever the counts change. `shipcad batch -q` makes none.
"""
from __future__ import annotations

import sys
import time

GOOD = ("ok", "flagged")


def time_left(total: int, done: int, ran: int, elapsed: float) -> float | None:
    """Seconds until the last model ends, at the pace the models run so far ended
    (`ran` of them, in `elapsed` seconds; models resumed without running do not count)."""
    if ran <= 0 or elapsed <= 0:
        return None
    return (total - done) * elapsed / ran


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "time left -"
    seconds = int(round(seconds))
    if seconds >= 3600:
        return f"time left {seconds // 3600}h{seconds % 3600 // 60:02d}m"
    if seconds >= 60:
        return f"time left {seconds // 60}m{seconds % 60:02d}s"
    return f"time left {seconds}s"


class BatchProgress:
    def __init__(self, stream=None, live: bool | None = None, clock=time.monotonic):
        self.stream = stream or sys.stderr
        self.live = self.stream.isatty() if live is None else live
        self.clock = clock
        self.total = self.done = self.resumed = 0
        self.state: tuple | None = None
        self.t0 = clock()
        self.drawn = 0.0
        self.line_shown = False

    def start(self, total: int, resumed: int) -> None:
        self.total, self.done, self.resumed = total, resumed, resumed
        self.t0 = self.clock()
        if resumed:
            self._print(f"  {resumed} of {total} models resumed: their outputs are complete")

    def model_ended(self, result) -> None:
        self._print(f"  {result.model}: {result.status} ({result.time_s:.1f} s)")

    def status_line(self, done: int, running: int, failed: int) -> str:
        left = time_left(self.total, done, done - self.resumed, self.clock() - self.t0)
        if done == self.total:
            left = 0.0
        return f"batch: {done}/{self.total} done, {running} running, {failed} failed, {_duration(left)}"

    def update(self, done: int, running: int, failed: int) -> None:
        state = (done, running, failed)
        now = self.clock()
        if self.live:
            if state != self.state or now - self.drawn >= 0.5:
                self._draw(self.status_line(*state))
                self.drawn = now
        elif state != self.state:
            print(self.status_line(*state), file=self.stream, flush=True)
        self.state = state

    def close(self) -> None:
        if self.live and self.line_shown:
            print(file=self.stream, flush=True)
            self.line_shown = False

    def _draw(self, text: str) -> None:
        self.stream.write("\r\x1b[2K" + text)
        self.stream.flush()
        self.line_shown = True

    def _print(self, text: str) -> None:
        if self.live and self.line_shown:
            self.stream.write("\r\x1b[2K")
            self.line_shown = False
        print(text, file=self.stream, flush=True)
        if self.live and self.state is not None:
            self._draw(self.status_line(*self.state))
