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
