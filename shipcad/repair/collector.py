"""Python's cycle collector held off while a step builds many objects and no cycles.

The collector runs a pass for every 700 containers made, and now and then a full pass
over every object alive: on the 30 x 30 grid the model, the pieces and the manifest,
millions of them, walked again and again while the description makes its entries
(3.0 s of the repair's CPU; 0.5 s with the description and the sharp-corner stage run
under `collector_paused`). Those steps, and the STEP's preparation, make lists, dicts
and entries that refer only to what exists already, so there is nothing for it to
find there; it resumes after them (and the objects made meanwhile are looked at once,
in its next pass).
"""
from __future__ import annotations

import gc
from contextlib import contextmanager


@contextmanager
def collector_paused():
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
