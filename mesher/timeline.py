"""When each step of a run ran, in every process, on one clock: report.json's `timeline`.

    timeline = Timeline()                      # origin: now (or the process's start)
    with timeline.span("score"):
        ...
    timeline.extend(worker_events)             # spans recorded in another process
    timeline.as_report()                       # [{"step", "process", "start_s", "end_s", "wall_s", "cpu_s"}]

A span is (step, process, start, end, cpu): start and end on `clock()`, one clock for
all the processes of the machine (CLOCK_BOOTTIME on Linux), so that the spans of the
command, the meshing worker and its face-group children can be laid side by side and
the gaps between them seen; cpu is the CPU time (user + system, all threads) the
process spent between start and end.
"""
from __future__ import annotations

import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

Span = tuple  # (step: str, process: str, start: float, end: float, cpu: float)


def clock() -> float:
    """Seconds on a clock every process of the machine shares."""
    try:
        return time.clock_gettime(time.CLOCK_BOOTTIME)
    except (AttributeError, OSError):  # not Linux
        return time.monotonic()


def process_cpu() -> float:
    return time.process_time()


def process_started() -> float | None:
    """When this process started, on `clock()` (Linux: /proc/self/stat; None elsewhere)."""
    try:
        with open("/proc/self/stat", "rb") as fh:
            stat = fh.read().decode(errors="replace")
        ticks = int(stat[stat.rindex(")") + 2:].split()[19])  # field 22, starttime
        return ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


@contextmanager
def span(step: str, into: list, process: str = "shipcad", cpu_clock=process_cpu):
    """Record the block as a span in `into` (also when it raises); `cpu_clock`: the
    process's CPU time, or `time.thread_time` for a block run in a thread of its own."""
    start, cpu = clock(), cpu_clock()
    try:
        yield
    finally:
        into.append((step, process, start, clock(), cpu_clock() - cpu))


@dataclass
class Timeline:
    origin: float = field(default_factory=clock)
    """The command's start: the report's times are seconds from it."""
    process: str = "shipcad"
    spans: list = field(default_factory=list)

    def span(self, step: str):
        return span(step, self.spans, self.process)

    def thread_span(self, step: str):
        """`span` for a block that runs in a thread beside the main one: its CPU is the thread's."""
        return span(step, self.spans, self.process, time.thread_time)

    def add(self, step: str, start: float, end: float, cpu: float, process: str | None = None) -> None:
        self.spans.append((step, process or self.process, start, end, cpu))

    def extend(self, spans) -> None:
        self.spans.extend(tuple(s) for s in spans or ())

    def as_report(self) -> list[dict]:
        """The spans from the origin, in order of start, ms resolution."""
        out = []
        for step, process, start, end, cpu in sorted(self.spans, key=lambda s: (s[2], s[3], s[0])):
            out.append({"step": step, "process": process, "start_s": round(start - self.origin, 3),
                        "end_s": round(end - self.origin, 3), "wall_s": round(end - start, 3),
                        "cpu_s": round(cpu, 3)})
        return out


class StepRecorder:
    """A progress reporter that turns a stage's counted steps into spans: a step of a new
    name ends the one before it (`finish` ends the last), and passes every report on to
    `forward` (the user's display, or None)."""

    def __init__(self, timeline: Timeline, prefix: str, forward=None):
        self.timeline, self.prefix, self.forward = timeline, prefix, forward
        self.current: tuple[str, float, float] | None = None

    def __call__(self, what) -> None:
        name = getattr(what, "stage", None)
        if name is not None and (self.current is None or self.current[0] != name):
            self.finish()
            self.current = (name, clock(), process_cpu())
        if self.forward is not None:
            self.forward(what)

    def finish(self) -> None:
        if self.current is not None:
            name, start, cpu = self.current
            self.timeline.add(f"{self.prefix}.{name}", start, clock(), process_cpu() - cpu)
            self.current = None


__all__ = ["StepRecorder", "Timeline", "clock", "process_cpu", "process_started", "span"]
