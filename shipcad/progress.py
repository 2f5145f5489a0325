"""The stages' progress (`mesher.progress.Step`s and notes) drawn for a person.

    with open_progress(sys.stderr, quiet=args.quiet) as progress:   # None when quiet
        run_model(path, folder, options, progress=progress)

On a terminal (the stream is a TTY and TERM is not "dumb") the running stage is a
`rich` bar with its count, the time it has taken and the time left, redrawn in place;
each stage, once finished, stays above it as a row of the same columns, among the
notes. Anywhere else the same steps are plain lines, as before there were bars
("  mesh 2D 40%"): a stage where it starts, a counted one also where it ends and every
few seconds between. Progress goes to the stream given (stderr), never to stdout, which holds the
results (`--json`).

`plain_line` is the one wording of a step as a line; the batch's client progress can
use `open_progress` as the commands do (its models as ``Step("models", done, total,
unit="models", detail=...)``) or `plain_line` for lines of its own.
"""
from __future__ import annotations

import os
import time
from contextlib import contextmanager

from mesher.progress import Step


def on_terminal(stream) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        tty = bool(isatty and isatty())
    except ValueError:  # a closed stream
        tty = False
    return tty and os.environ.get("TERM", "") != "dumb"


@contextmanager
def open_progress(stream, quiet: bool = False):
    """A reporter for the stages (`mesher.progress.Report`), drawn on `stream`, or None
    when `quiet`; the bars are taken down however the block ends, so that an error
    line prints below them."""
    if quiet:
        yield None
        return
    drawing = Bars(stream) if on_terminal(stream) else PlainLines(stream)
    try:
        yield drawing
    except BaseException:
        drawing.close(finished=False)
        raise
    drawing.close()


def plain_line(step: Step, elapsed_s: float) -> str:
    """``mesh 2D 65% 48/66 faces (1/2 groups), 1.2 s, 0.6 s left``: the stage, the
    engine's share done where it gives one, the count, and the time taken and left."""
    words = [step.stage]
    if step.fraction is not None:
        words.append(f"{100 * step.fraction:.0f}%")
    if step.total is not None:
        words.append(f"{step.done}/{step.total} {step.unit}".rstrip())
    text = " ".join(words)
    if step.detail:
        text += f" ({step.detail})" if step.total is not None else f": {step.detail}"
    if step.total and step.done >= step.total:
        text += f", {elapsed_s:.1f} s"
    elif step.total and step.done > 0:
        text += f", {elapsed_s:.1f} s, {seconds_left(step, elapsed_s):.0f} s left"
    return text


def seconds_left(step: Step, elapsed_s: float) -> float:
    """The time left at the pace so far."""
    return elapsed_s * (step.total - step.done) / step.done


PLAIN_EVERY_S = 5.0
"""A counted stage's plain lines: where it starts, where it ends, and between them one
at most every this many seconds (a log, not an animation)."""


class PlainLines:
    """Steps as plain lines on a stream that is no terminal."""

    def __init__(self, stream):
        self.stream = stream
        self.stage: str | None = None
        self.started = self.printed = 0.0

    def __call__(self, what: Step | str) -> None:
        if isinstance(what, str):
            self._print(what)
            return
        if not what.logged:
            return
        now = time.monotonic()
        first = what.stage != self.stage
        if first:
            self.stage, self.started = what.stage, now
        ended = what.total is not None and what.done >= what.total
        if what.total is not None and not (first or ended or now - self.printed >= PLAIN_EVERY_S):
            return
        self.printed = now
        self._print(plain_line(what, now - self.started))

    def _print(self, text: str) -> None:
        print(f"  {text}", file=self.stream, flush=True)

    def close(self, finished: bool = True) -> None:
        pass


STAGE_WIDTH = 30
"""Columns of the stage's name: the rows line up, the running one and those printed."""


class Bars:
    """Steps as `rich` bars on a terminal: the running stage's bar redrawn in place, each
    finished stage printed once above it as a row of the same columns, the notes too
    (so a frame is one row, whatever the number of stages)."""

    def __init__(self, stream):
        from rich.console import Console
        from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
        from rich.table import Column

        self.console = Console(file=stream, highlight=False, markup=False)
        unicode = (self.console.encoding or "").lower().startswith("utf")
        count, left = _columns()
        self.bars = Progress(
            SpinnerColumn("dots" if unicode else "line", finished_text="\u2713" if unicode else "done"),
            TextColumn("{task.description}", markup=False,
                       table_column=Column(width=STAGE_WIDTH, no_wrap=True, overflow="ellipsis")),
            BarColumn(), TimeElapsedColumn(), left(table_column=Column(width=10, no_wrap=True)),
            count(table_column=Column(no_wrap=True, overflow="ellipsis")),
            console=self.console, redirect_stdout=False, refresh_per_second=4,
        )
        self.task = None
        self.stage: str | None = None
        self.total: int | None = None
        self.bars.start()

    def __call__(self, what: Step | str) -> None:
        if isinstance(what, str):
            self.bars.console.print(f"  {what}", markup=False, highlight=False)
            return
        if what.stage != self.stage:
            self._finish()
            self.stage = what.stage
            self.task = self.bars.add_task(what.stage, total=what.total, counted=what.total is not None,
                                           unit=what.unit, detail=what.detail)
        self.total = what.total
        self.bars.update(self.task, total=what.total, completed=what.done, counted=what.total is not None,
                         unit=what.unit, detail=what.detail)
        if what.total is not None and what.done >= what.total:  # all counted: its row goes up now
            self._finish()
            self.stage = None

    def _finish(self, done: bool = True) -> None:
        """The running stage ends (`done`: complete, whatever it last said): printed
        once as a row above the bar, and taken off the redrawn part."""
        if self.task is None:
            return
        if done:
            total = self.total or 1
            self.bars.update(self.task, total=total, completed=total)
        task = next(t for t in self.bars.tasks if t.id == self.task)
        self.bars.remove_task(self.task)
        self.bars.refresh()  # else the print below redraws the last frame, this stage unfinished, beneath it
        self.bars.console.print(self.bars.make_tasks_table([task]))
        self.task = None

    def close(self, finished: bool = True) -> None:
        """Take the bars down; the last stage is marked done only if the work `finished`."""
        self._finish(done=finished)
        self.bars.stop()


def _columns():
    """The two columns of ours (classes made on first use: rich loads only with a terminal)."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    class Count(ProgressColumn):
        """``48/66 faces  1/2 groups``, or the detail alone for a stage not counted."""

        def render(self, task):
            fields = task.fields
            detail = fields.get("detail") or ""
            if not fields.get("counted"):
                return Text(detail)
            count = f"{int(task.completed)}/{int(task.total)} {fields.get('unit', '')}".rstrip()
            return Text(f"{count}  {detail}" if detail else count)

    class Left(ProgressColumn):
        """The time left of a counted stage, at its pace so far."""

        def render(self, task):
            if not task.fields.get("counted") or task.finished or not task.completed or task.elapsed is None:
                return Text("")
            left = task.elapsed * (task.total - task.completed) / task.completed
            minutes, seconds = divmod(int(round(left)), 60)
            return Text(f"{minutes}:{seconds:02d} left")

    return Count, Left
