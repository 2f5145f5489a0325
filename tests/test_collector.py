"""The repair's description, its sharp-corner stage and the STEP's preparation run with
Python's cycle collector held off (`mesher.resources.collector_paused`, issue 10 item 4).
That is sound only while they make no cyclic garbage: with the collector off for a
whole repair and STEP preparation, what it then finds unreachable stays a handful of
objects, the same on a model twelve times larger (none per face or edge)."""
from __future__ import annotations

import gc

import pytest

from conftest import FIXTURES


def _cyclic_garbage_of(name: str) -> tuple[int, int]:
    from shipcad.api import load
    from shipcad.cad_export import prepare_step
    from shipcad.repair import repair

    model, _ = load(FIXTURES / f"{name}.json")
    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    try:
        repaired = repair(model)
        prepare_step(repaired.shape, repaired.manifest, repaired.manifest.tolerance)
        return gc.collect(), len(repaired.manifest.faces)
    finally:
        if enabled:
            gc.enable()


def test_the_steps_without_the_collector_make_no_cyclic_garbage_per_entity():
    small, small_faces = _cyclic_garbage_of("deck_panel")
    large, large_faces = _cyclic_garbage_of("grid_4x4")
    assert large_faces > 10 * small_faces
    assert large <= 50 and large <= small + 10, (small, large)


def test_the_collector_is_back_on_after_a_paused_step_even_when_it_fails():
    from mesher.resources import collector_paused

    assert gc.isenabled()
    with pytest.raises(ValueError):
        with collector_paused():
            assert not gc.isenabled()
            raise ValueError("a step failing")
    assert gc.isenabled()
    gc.disable()
    try:
        with collector_paused():
            pass
        assert not gc.isenabled(), "a caller's own pause is left as it was"
    finally:
        gc.enable()
