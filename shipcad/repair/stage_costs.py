"""What each step of the repair costs: wall and CPU seconds, and its highest memory.

The process's high-water mark (VmHWM) says a step's peak exactly when the step
raised it. A step that did not raise it peaked lower, somewhere between its start and
its end: a thread samples the resident memory (VmRSS) every few milliseconds while
the steps run, and the step's peak is the highest sample, its start or its end. (The
mark is not reset per step, as /proc/self/clear_refs could: that would also reset
the peak the parent reads from `wait4`.) The sampler waits while OCCT holds Python's
lock in a long call, which is where the mark is exact.
"""
from __future__ import annotations

import threading
import time
from contextlib import contextmanager

from mesher.resources import peak_rss_mb, rss_mb

SAMPLE_INTERVAL_S = 0.005


class StageCosts:
    """`with StageCosts() as costs: with costs.stage("fuse"): ...`; then `costs.costs`:
    name -> seconds, cpu_seconds, rss_mb (at the end), peak_rss_mb (the process's so
    far), stage_peak_rss_mb (the highest during the step). A step entered again (done
    in parts, something else in between) adds its seconds to the earlier part's."""

    def __init__(self, prefix: str = "repair.", clock=time.process_time):
        """`clock`: the CPU seconds counted (`time.thread_time` for steps run in a thread)."""
        self.prefix = prefix
        self.clock = clock
        self.costs: dict[str, dict] = {}
        self._highest = 0.0
        self._step = 0  # which step the samples are for: one read before a step began is not its
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._sampler = threading.Thread(target=self._sample, name="stage-costs", daemon=True)

    def __enter__(self) -> "StageCosts":
        self._sampler.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        self._sampler.join()

    def _sample(self) -> None:
        while not self._done.wait(SAMPLE_INTERVAL_S):
            step, now = self._step, rss_mb()
            with self._lock:
                if step == self._step:
                    self._highest = max(self._highest, now)

    @contextmanager
    def stage(self, name: str):
        mark_before, at_start = peak_rss_mb(), rss_mb()
        with self._lock:
            self._step += 1
            self._highest = at_start
        started, cpu = time.perf_counter(), self.clock()
        try:
            yield
        finally:
            mark_after, at_end = peak_rss_mb(), rss_mb()
            peak = mark_after if mark_after > mark_before else max(self._highest, at_start, at_end)
            seconds, cpu_seconds = time.perf_counter() - started, self.clock() - cpu
            earlier = self.costs.get(self.prefix + name)
            if earlier is not None:  # a step done in parts: its times add up, its peak is the highest
                seconds += earlier["seconds"]
                cpu_seconds += earlier["cpu_seconds"]
                peak = max(peak, earlier["stage_peak_rss_mb"])
            self.costs[self.prefix + name] = {
                "seconds": round(seconds, 4), "cpu_seconds": round(cpu_seconds, 4),
                # the kernel's mark may lag a sample of the resident memory a little
                "rss_mb": round(at_end, 1), "peak_rss_mb": round(max(mark_after, peak), 1),
                "stage_peak_rss_mb": round(peak, 1), "process": "shipcad",
            }
