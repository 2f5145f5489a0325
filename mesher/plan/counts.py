"""Segment counts for structured patches: opposite sides get equal numbers (`solve_counts`).

Opposite sides made of one edge each tie those edges into one class (same count);
sides of several edges give sum constraints, met by raising the counts of the
shorter side's classes. A patch is given up ("culprit") when it inflates a class
beyond `inflation_limit` x its natural count, when its opposite sides' nodes are
skewed beyond `skew_limit`, or when its corner elements are too stretched.
"""
from __future__ import annotations

import math
from collections import ChainMap, defaultdict
from dataclasses import dataclass, field

from .structured import Patch


@dataclass(frozen=True)
class CountProblem:
    patches: list[Patch]
    fixed: dict[int, int]
    """Edge -> its exact segment count (the manifest's divisions, and earlier results)."""
    natural: dict[int, float]
    """Edge -> length / target size: the count it would get on its own."""
    length: dict[int, float]
    """Edge -> its length, for every edge of the patches."""
    inflation_limit: float = 1.5
    skew_limit: float = 20.0
    """Degrees."""
    aspect_limit: float = 3.0
    aspect_faces: frozenset[int] = frozenset()
    """Faces whose corner-element aspect is checked (the non-web ones)."""


@dataclass
class CountSolution:
    counts: dict[int, int]
    """Edge -> segment count, for every edge of the patches."""
    ok: dict[int, bool]
    """Face -> whether its opposite sides got equal counts."""
    culprits: list[tuple[int, str]] = field(default_factory=list)
    """(face, why) for the patches to drop, in the order found."""


class _Classes:
    """Union-find over edges; the smaller index is a class's root."""

    def __init__(self):
        self.parent: dict[int, int] = {}

    def find(self, e: int) -> int:
        parent = self.parent
        parent.setdefault(e, e)
        while parent[e] != e:
            parent[e] = parent[parent[e]]
            e = parent[e]
        return e

    def join(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb)] = min(ra, rb)


def solve_counts(problem: CountProblem) -> CountSolution:
    """Counts with equal segments on opposite sides of every patch, and the patches to drop."""
    classes = _Classes()
    known = classes.parent
    for s in problem.patches:
        for side in s.sides:
            for e in side:
                known.setdefault(e, e)  # in the classes from here on (`find` would walk to its root too)
        for a, b in s.opposite_pairs():
            if len(a) == 1 and len(b) == 1:
                classes.join(a[0], b[0])
    # the classes are settled: every edge's root once, looked up from here on (2 million
    # walks up the tree on the 30 x 30 grid otherwise)
    root = {e: classes.find(e) for e in classes.parent}
    find = root.__getitem__
    ccount, cnat, cfixed, conflict = _class_counts(classes, problem, root)
    multi = [(s, a, b) for s in problem.patches for a, b in s.opposite_pairs() if not (len(a) == 1 and len(b) == 1)]
    _balance_sums(multi, ccount, cnat, cfixed, find)

    inflated = {r for r in ccount if r not in cfixed and ccount[r] > problem.inflation_limit * cnat[r] + 1}
    culprits: list[tuple[int, str]] = []
    seen: set[int] = set()
    for s, a, b in multi:
        if s.face not in seen and any(find(e) in inflated for e in a + b):
            culprits.append((s.face, "inflation"))
            seen.add(s.face)
    counts = {e: ccount[r] for e, r in root.items()}
    ok = {}
    tan_lim = math.tan(math.radians(problem.skew_limit))
    count_of = counts.__getitem__
    for s in problem.patches:
        good = all(count_of(a[0]) == count_of(b[0]) if len(a) == 1 and len(b) == 1
                   else sum(map(count_of, a)) == sum(map(count_of, b)) for a, b in s.opposite_pairs())
        good = good and not (conflict and any(find(e) in conflict for side in s.sides for e in side))
        ok[s.face] = good
        if not good or s.face in seen:
            continue
        # four sides of one edge each, opposite counts equal: the nodes meet, no skew
        single = all(len(side) == 1 for side in s.sides)
        why = None if single else _skew(s, counts, problem.length, tan_lim)
        if why is None and problem.aspect_limit > 0 and s.face in problem.aspect_faces \
                and corner_aspect(s, counts, problem.length) > problem.aspect_limit:
            why = "aspect"
        if why is not None:
            culprits.append((s.face, why))
            seen.add(s.face)
    return CountSolution(counts, ok, culprits)


def _class_counts(classes: _Classes, problem: CountProblem, root: dict[int, int]):
    """Per class: its starting count (the fixed one, else the natural one), its natural
    count, which classes are fixed, and which have contradicting fixed counts. `root`:
    every edge's class."""
    members: dict[int, list[int]] = defaultdict(list)
    for e in sorted(classes.parent):
        members[root[e]].append(e)
    ccount: dict[int, int] = {}
    cnat: dict[int, float] = {}
    cfixed: set[int] = set()
    conflict: set[int] = set()
    for r, es in members.items():
        fx = {problem.fixed[e] for e in es if e in problem.fixed}
        if len(fx) > 1:
            conflict.add(r)
        natural = max(problem.natural.get(e, 1.0) for e in es)
        if fx:
            ccount[r] = max(fx)
            cfixed.add(r)
        else:
            ccount[r] = max(1, int(round(natural)))
        cnat[r] = max(1.0, natural)
    return ccount, cnat, cfixed, conflict


def _balance_sums(multi, ccount, cnat, cfixed, find, rounds: int = 200) -> None:
    """Raise the free classes of the shorter side of each multi-edge pair until the sums meet."""
    for _ in range(rounds):
        changed = False
        for _s, a, b in multi:
            na = sum(ccount[find(e)] for e in a)
            nb = sum(ccount[find(e)] for e in b)
            if na == nb:
                continue
            short = a if na < nb else b
            free = sorted({find(e) for e in short} - cfixed)
            if not free:
                continue
            for _ in range(abs(na - nb)):
                r = max(free, key=lambda r: (cnat[r] / ccount[r], -r))
                ccount[r] += 1
            changed = True
        if not changed:
            break


def _skew(s: Patch, counts, length, tan_lim: float) -> str | None:
    for (a, b), (p, q) in ((s.long_sides, s.height_sides), (s.height_sides, s.long_sides)):
        dev = side_offset(a, b, counts, length)
        if dev == 0.0:  # the nodes meet (most patches): no width is small enough to matter
            continue
        width = 0.5 * (sum(length[e] for e in p) + sum(length[e] for e in q))
        if dev > tan_lim * width + 1e-9:
            return f"skew {dev:.0f}/{width:.0f}"
    return None


def corner_aspect(s: Patch, counts: dict[int, int], length: dict[int, float]) -> float:
    """Largest aspect ratio of the corner elements of a structured patch (element edge
    along each side taken as the side's first / last edge length over its count)."""
    def steps(sides):  # the element edge at each end of each side, those of some length
        out = []
        for side in sides:
            for e in (side[0], side[-1]):
                step = length[e] / max(counts[e], 1)
                if step > 0:
                    out.append(step)
        return out

    along, across = steps(s.long_sides), steps(s.height_sides)
    if not along or not across:
        return 1.0
    # the worst pair of an element edge along and one across: the longest of one kind
    # over the shortest of the other
    return max(1.0, max(along) / min(across), max(across) / min(along))


def side_offset(a, b, counts: dict[int, int], length: dict[int, float]) -> float:
    """Largest offset (length units) between the i-th nodes of two opposite sides when
    both are laid along their mean length (b runs the other way round the loop)."""
    if len(a) == 1 and len(b) == 1:  # both evenly divided: the nodes meet (most patches; 30 x 30: 3 s)
        return 0.0 if counts[a[0]] == counts[b[0]] else math.inf
    if sum(counts[e] for e in a) != sum(counts[e] for e in b):
        return math.inf

    def positions(side):  # the nodes as shares of the side's length, in floats (a few dozen: numpy's calls cost more)
        pos = [0.0]
        for e in side:
            step = length[e] / counts[e]
            base = pos[-1]
            pos.extend([base + step * (k + 1) for k in range(counts[e])])
        last = pos[-1]
        return [p / last for p in pos] if last > 0 else pos
    fa = positions(a)
    fb = positions(b)
    mean = 0.5 * (sum(length[e] for e in a) + sum(length[e] for e in b))
    n = len(fa)
    return max(abs(x - (1.0 - fb[n - 1 - i])) for i, x in enumerate(fa)) * mean


FAN_SEGMENTS = 2
"""How many more segments the inner side of a notched strip (split-line pieces and the
opening's edges) gets than its far side. A row of quads one element across closes when
the two differ by an even number, two for each element that fans out at one end of the
opening. Measured on double_bottom's 600 x 400 holes (webs 25-27, triangles / irregular
quads / mean eta): the mesher's own counts 30 / 12 / 0.614, 0: 24 / 0 / 0.491-0.534,
2: 12 / 0-2 / 0.631-0.634, 4: 24 / 6-8 / 0.585-0.588."""


def notched_divisions(notches: list[Patch], divisions: dict[int, int], natural: dict[int, float],
                      length: dict[int, float], fan: int | dict[int, int] = FAN_SEGMENTS) -> dict[int, int]:
    """Exact counts for the edges of web strips notched by an opening and meshed free:
    the far side and the split-line pieces keep their counts (the solved ones, else
    length / size), the opening's edges share the far side's count plus `fan` less the
    pieces', in proportion to their lengths (largest remainders), so that the row from
    the far side to the opening closes. `notches`: the strips as
    `structured.notch_layout` lays them (inner side first), in any order; a strip whose
    opening's short edges would take more than their share, or that another strip's
    counts already fix, keeps the mesher's counts."""
    out: dict[int, int] = {}
    for patch in sorted(notches, key=lambda p: p.face):
        inner, outer = list(patch.long_sides[0]), list(patch.long_sides[1])
        known = ChainMap(out, divisions)  # not a merged copy per strip: 30 x 30 grid 3.5 s -> 0.1 s
        hole = [e for e in inner if e not in known and e in natural and e not in outer]
        if not hole:
            continue
        count = {e: known.get(e, max(1, int(round(natural.get(e, 1.0))))) for e in inner + outer}
        pieces = [e for e in inner if e not in hole]
        fans = fan.get(patch.face, FAN_SEGMENTS) if isinstance(fan, dict) else fan
        n_hole = sum(count[e] for e in outer) + fans - sum(count[e] for e in pieces)
        if n_hole < len(hole):
            continue
        total = sum(length[e] for e in hole)
        share = {e: n_hole * length[e] / total for e in hole}
        base = apportion(n_hole, share)
        if base is None:
            continue  # the short edges would take more than their share: left to the mesher
        out.update({e: count[e] for e in outer + pieces if e not in divisions})
        out.update(base)
    return out


def apportion(total: int, share: dict[int, float]) -> dict[int, int] | None:
    """`total` segments over the edges of `share` (edge -> its exact share), one at least
    each, the largest remainders getting the segments left over. None where one at least
    each already takes more than `total`: taking the difference off the long edges would
    stretch their elements (deck_panel's 300 mm side in one segment along a 33 mm
    ligament), so the mesher's own counts are the lesser evil."""
    base = {e: max(1, int(share[e])) for e in share}
    for e in sorted(share, key=lambda e: (-(share[e] - base[e]), e)):  # largest remainders first
        if sum(base.values()) >= total:
            break
        base[e] += 1
    return base if sum(base.values()) == total else None
