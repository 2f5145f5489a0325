"""Large-profile fuzzing of the pipeline on random stiffened structures.

    python bench/fuzz.py [--examples 500] [--seed 0] [--out fuzz-failures] [--shuffle-every 10] [--reorient]

Draws structures with hypothesis (fixtures/random_structures.py: random girders,
openings, flanges, stiffeners, response points and slips below the tolerance), runs
validate -> repair -> mesh on each and checks the invariants of
`fixtures.random_structures.check_invariants`; every `--shuffle-every`-th example is
also run shuffled and must give the same mesh. Each example also draws one of the
perturbations of fixtures/perturbations.py (or none): "duplicate" (one entity given
twice on renumbered points: the repair must report it merged, and the mesh must be
the one of the structure without it) or "reverse" (some plates' corner loops
reversed: the invariants must hold all the same). Prints figures: examples tried,
failures found (each minimal failing example, as hypothesis shrinks it, saved as
OUT/<n>-<kind>.json with its parameters and violations), invariant violations by kind.
Exit 0 when nothing failed, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fixtures.perturbations import duplicate_entity, reverse_loops  # noqa: E402
from fixtures.random_structures import (  # noqa: E402
    check_invariants, mesh_signature, params_strategy, random_structure, shuffled,
)

PERTURBATIONS = ("none", "duplicate", "reverse")


def duplicate_violations(doc, info, base, pseed, folder) -> list[str]:
    """The structure with one entity given twice must report the merge and mesh as before."""
    twice, (dropped, kept) = duplicate_entity(doc, pseed)
    again = check_invariants(twice, info, folder)
    bad = [f"duplicate {dropped}: {v}" for v in again.violations]
    fixes = (again.report or {}).get("repair", {}).get("fixes", [])
    merged = [f["entities"] for f in fixes if f["kind"] == "merged_duplicate"]
    if again.report is not None and [dropped, kept] not in merged:
        bad.append(f"duplicate {dropped} of {kept} not reported merged (merged: {merged})")
    if again.mesh is not None and mesh_signature(again.mesh) != mesh_signature(base.mesh):
        a, b = mesh_signature(base.mesh), mesh_signature(again.mesh)
        bad.append(f"duplicate {dropped} gives another mesh: {', '.join(k for k in a if a[k] != b[k])} differ")
    return bad


def kind_of(violation: str) -> str:
    """A violation's kind: its text without numbers and details."""
    head = violation.split(":")[0]
    return re.sub(r"[-+]?\d[\d.e+-]*", "N", head).strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0, help="hypothesis seed (reproducible runs)")
    ap.add_argument("--out", default="fuzz-failures", help="folder for the minimal failing examples")
    ap.add_argument("--shuffle-every", type=int, default=10, help="check shuffle invariance every N-th example")
    ap.add_argument("--reorient", action="store_true",
                    help="with each shuffle check, also swap rod ends and rotate/reverse corner loops "
                         "(counted apart, not as failures)")
    ap.add_argument("--no-shrink", action="store_true", help="report failures as found, without shrinking")
    args = ap.parse_args(argv)

    out = Path(args.out)
    stats = {"tried": 0, "failed": 0, "violations": Counter(), "time": 0.0, "rotations": 0, "rotation_differs": 0,
             "perturbed": Counter()}
    failures: dict[str, tuple] = {}  # kind -> (params, seed, doc, violations): the last (smallest) seen
    t0 = time.perf_counter()

    def one(params, seed, order, shuffle: bool, perturb: str = "none", pseed: int = 0):
        doc, info = random_structure(params, seed)
        stats["perturbed"][perturb] += 1
        if perturb == "reverse":
            doc, _ = reverse_loops(doc, pseed)
        with tempfile.TemporaryDirectory() as tmp:
            outcome = check_invariants(doc, info, f"{tmp}/a")
            violations = list(outcome.violations)
            if perturb == "duplicate" and outcome.mesh is not None:
                violations += duplicate_violations(doc, info, outcome, pseed, f"{tmp}/d")
            if shuffle and outcome.mesh is not None:
                again = check_invariants(shuffled(doc, order), info, f"{tmp}/b")
                if again.mesh is None:
                    violations.append(f"shuffled input failed: {again.violations}")
                else:
                    a, b = mesh_signature(outcome.mesh), mesh_signature(again.mesh)
                    diff = [k for k in a if a[k] != b[k]]
                    if diff:
                        violations.append(f"shuffled input gives another mesh: {', '.join(diff)} differ")
                    if args.reorient:  # not an invariant the pipeline promises: counted apart
                        rot = check_invariants(shuffled(doc, order, reorient=True), info, f"{tmp}/c")
                        stats["rotations"] += 1
                        if rot.mesh is None or mesh_signature(rot.mesh) != a:
                            stats["rotation_differs"] += 1
        return doc, info, violations

    phases = [Phase.explicit, Phase.reuse, Phase.generate, Phase.target]
    if not args.no_shrink:
        phases.append(Phase.shrink)

    @settings(max_examples=args.examples, deadline=None, database=None, phases=phases,
              suppress_health_check=list(HealthCheck), report_multiple_bugs=True, print_blob=False)
    @given(params=params_strategy(), seed=st.integers(0, 2**16), order=st.integers(0, 2**16),
           pick=st.integers(0, max(args.shuffle_every, 1) - 1),
           perturb=st.sampled_from(PERTURBATIONS), pseed=st.integers(0, 2**16))
    def explore(params, seed, order, pick, perturb, pseed):
        stats["tried"] += 1
        shuffle = args.shuffle_every > 0 and pick == 0  # drawn, so that a shrunk example repeats it
        try:
            doc, info, violations = one(params, seed, order, shuffle, perturb, pseed)
        except Exception as exc:  # an exception is a finding too
            doc, info, violations = None, None, [f"exception: {type(exc).__name__}: {exc}"]
        if violations:
            stats["failed"] += 1
            for v in violations:
                stats["violations"][kind_of(v)] += 1
            kind = kind_of(violations[0])
            failures[kind] = (params, seed, order if shuffle else None, doc, violations, info.slips if info else None,
                              perturb, pseed)
            print(f"  #{stats['tried']}: {violations[0][:160]}", flush=True)
            raise AssertionError(kind)  # lets hypothesis shrink it
        if stats["tried"] % 10 == 0:
            print(f"  {stats['tried']} examples, {stats['failed']} failing, "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)

    from hypothesis import seed as hseed

    try:
        hseed(args.seed)(explore)()
    except BaseException as exc:  # hypothesis re-raises the (shrunk) failures at the end
        if isinstance(exc, KeyboardInterrupt):
            print("interrupted", file=sys.stderr)
    stats["time"] = time.perf_counter() - t0

    if failures:
        out.mkdir(parents=True, exist_ok=True)
    for n, (kind, (params, seed, order, doc, violations, slips, perturb, pseed)) in enumerate(
            sorted(failures.items()), start=1):
        from dataclasses import asdict

        path = out / f"{n}-{re.sub(r'[^a-z0-9]+', '-', kind.lower()).strip('-')[:40]}.json"
        path.write_text(json.dumps({"kind": kind, "params": asdict(params), "seed": seed, "shuffle_order": order,
                                    "slips": slips, "perturbation": perturb, "perturbation_seed": pseed,
                                    "violations": violations, "input": doc}, indent=1))
        print(f"minimal example of '{kind}': {path}")
        print(f"    random_structure({params!r}, {seed}); shuffled(doc, {order}); perturbation {perturb} "
              f"seed {pseed}  -> {violations[0][:200]}")
    print(f"examples tried: {stats['tried']}  (hypothesis calls, shrinking included)")
    print(f"failing examples: {stats['failed']}; distinct failures: {len(failures)}")
    print("perturbations: " + ", ".join(f"{k} {stats['perturbed'][k]}" for k in PERTURBATIONS))
    print("invariant violations:" + ("" if stats["violations"] else " none"))
    for kind, n in stats["violations"].most_common():
        print(f"  {n:5d}  {kind}")
    if stats["rotations"]:
        print(f"reoriented (rod ends swapped, corner loops rotated): {stats['rotation_differs']} of "
              f"{stats['rotations']} gave another mesh (not counted as failures)")
    print(f"time: {stats['time']:.0f} s")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
