"""Property-based fuzzing of the whole pipeline on random stiffened structures with
modelling slips below the tolerance (fixtures/random_structures.py).

Small profile, so that the suite stays fast; `bench/fuzz.py` runs the large one.
A failure here is a finding about the repair or the mesher: the minimal example
hypothesis prints is the report to file, not something to work around here.
"""
from __future__ import annotations

import tempfile

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np

from fixtures.perturbations import duplicate_entity, reverse_loops, reversed_plate
from fixtures.random_structures import check_invariants, mesh_signature, params_strategy, random_structure, shuffled

SMALL = settings(max_examples=8, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@SMALL
@given(params=params_strategy(), seed=st.integers(0, 2**16))
def test_random_structures_repair_and_mesh_cleanly(params, seed):
    doc, info = random_structure(params, seed)
    with tempfile.TemporaryDirectory() as tmp:
        outcome = check_invariants(doc, info, tmp)
    assert outcome.violations == [], (info.slips, outcome.violations)


@settings(max_examples=3, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(params=params_strategy(), seed=st.integers(0, 2**16), order=st.integers(0, 2**16))
def test_the_same_structure_shuffled_gives_the_same_mesh(params, seed, order):
    doc, info = random_structure(params, seed)
    with tempfile.TemporaryDirectory() as tmp:
        first = check_invariants(doc, info, f"{tmp}/a")
        second = check_invariants(shuffled(doc, order), info, f"{tmp}/b")
    assert first.mesh is not None and second.mesh is not None, (first.violations, second.violations)
    a, b = mesh_signature(first.mesh), mesh_signature(second.mesh)
    for key in ("nodes", "quads", "trias", "beams"):
        assert a[key] == b[key], (key, len(a[key]), len(b[key]), info.slips)


@settings(max_examples=3, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(params=params_strategy(), seed=st.integers(0, 2**16), pseed=st.integers(0, 2**16))
def test_an_entity_given_twice_on_renumbered_points_is_merged_and_meshes_the_same(params, seed, pseed):
    doc, info = random_structure(params, seed)
    twice, (dropped, kept) = duplicate_entity(doc, pseed)
    with tempfile.TemporaryDirectory() as tmp:
        first = check_invariants(doc, info, f"{tmp}/a")
        second = check_invariants(twice, info, f"{tmp}/b")
    assert second.violations == [], (dropped, second.violations)
    merged = [f["entities"] for f in second.report["repair"]["fixes"] if f["kind"] == "merged_duplicate"]
    assert merged == [[dropped, kept]]
    a, b = mesh_signature(first.mesh), mesh_signature(second.mesh)
    for key in ("nodes", "quads", "trias", "beams"):
        assert a[key] == b[key], (key, dropped, info.slips)


@settings(max_examples=3, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(params=params_strategy(), seed=st.integers(0, 2**16), pseed=st.integers(0, 2**16))
def test_reversed_corner_loops_repair_and_mesh_cleanly(params, seed, pseed):
    doc, info = random_structure(params, seed)
    reversed_doc, plates = reverse_loops(doc, pseed)
    with tempfile.TemporaryDirectory() as tmp:
        outcome = check_invariants(reversed_doc, info, tmp)
    assert outcome.violations == [], (plates, info.slips, outcome.violations)


def test_a_reversed_loop_keeps_its_openings_in_place():
    from shipcad.geom import corners_array, local_frame
    from shipcad.readers import from_data

    doc, _ = random_structure(_with_openings(), 1)
    doc["plates"] = [reversed_plate(p) if p.get("openings") else p for p in doc["plates"]]
    before, after = from_data(random_structure(_with_openings(), 1)[0]), from_data(doc)
    holed = [i for i, p in before.plates.items() if p.openings]
    assert len(holed) == 2 and all(after.plates[i].corners != before.plates[i].corners for i in holed)
    for ident in holed:
        frames = [local_frame(corners_array(m, m.plates[ident])) for m in (before, after)]
        for o, p in zip(before.plates[ident].openings, after.plates[ident].openings):
            a = frames[0][0] + o.x * frames[0][1] + o.y * frames[0][2]
            b = frames[1][0] + p.x * frames[1][1] + p.y * frames[1][2]
            assert abs(a - b).max() < 1e-6
            axis_a = np.cos(np.radians(o.phi)) * frames[0][1] + np.sin(np.radians(o.phi)) * frames[0][2]
            axis_b = np.cos(np.radians(p.phi)) * frames[1][1] + np.sin(np.radians(p.phi)) * frames[1][2]
            assert abs(axis_a - axis_b).max() < 1e-9


def _with_openings():
    from fixtures.random_structures import Params

    return Params(girders=2, openings=(1, 2), opening_shape="rounded_rectangle", flanges=(True, False))
