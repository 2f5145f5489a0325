"""Progress as every stage reports it: a `Step` (what runs, how far) or a line of text.

A stage is handed a reporter, ``report(Step | str)`` or None, and calls it through
`report`. The repair, the mesher worker and its face groups, scoring and the exports
all report the same `Step`s; `shipcad.progress` draws them (bars on a terminal, plain
lines otherwise). This module is the protocol only, and imports nothing heavy, so that
the mesher, which never imports shipcad, reports to the same drawing.

The engines keep their own callback, ``progress(stage, fraction)``
(`mesher.engines.base.Progress`); a counted step reaches it through `send`, which
hands the whole `Step` to a callback that has a ``step`` method (`EngineProgress`, the
worker's pipe) and only the stage and fraction to any other.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Union


@dataclass(frozen=True)
class Step:
    """A stage, and how far it has come. A new `stage` name ends the one before."""

    stage: str
    """What runs: "fuse", "describe", "mesh 2D", "score", "export"..."""
    done: int = 0
    total: int | None = None
    """Units in all (None: not counted; shown as a spinner and the time it has taken)."""
    unit: str = ""
    """What is counted: "faces", "files"..."""
    detail: str = ""
    """A few words beside the count ("3/14 groups", "mesh.bdf")."""
    fraction: float | None = None
    """The engine's share of its whole run, for callbacks that take (stage, fraction)."""
    logged: bool = True
    """False: a stage drawn as a bar (so that its time is not put on the stage before)
    but not worth a plain line, such as the meshing process starting: a bad input it
    finds is then the only line on stderr."""


Report = Callable[[Union[Step, str]], None]
"""What a stage reports to: a `Step`, or a line of text (a note between the steps)."""


def report(reporter: Report | None, what: Step | str) -> None:
    if reporter is not None:
        reporter(what)


def counted(reporter: Report | None, stage: str, parts: tuple[str, ...], unit: str = "steps"):
    """A stage made of named parts: ``tick(i)`` reports that i parts are done and part i
    runs (its name the step's detail); ``tick(len(parts))``, that all are. Returns ``tick``."""

    def tick(i: int) -> None:
        report(reporter, Step(stage, done=i, total=len(parts), unit=unit, detail=parts[i] if i < len(parts) else ""))

    return tick


def send(callback, step: Step) -> None:
    """An engine's step to its callback: the whole step where it takes one, else
    ``callback(stage, fraction)``."""
    if callback is None:
        return
    take = getattr(callback, "step", None)
    if take is not None:
        take(step)
    else:
        callback(step.stage, step.fraction if step.fraction is not None else 0.0)


class EngineProgress:
    """The engines' ``(stage, fraction)`` callback over a stage reporter; `step` takes
    counted steps whole. The engine's closing "done" is no stage of its own."""

    def __init__(self, reporter: Report):
        self.reporter = reporter

    def __call__(self, stage: str, fraction: float) -> None:
        if stage != "done":
            self.reporter(Step(stage, fraction=fraction))

    def step(self, step: Step) -> None:
        self.reporter(step)
