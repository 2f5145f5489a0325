"""What a class surveyor counts on a web: the elements a line across the web's height
crosses, at evenly spaced positions along the web (positions through an opening left
out), from the mesh alone. Elements are counted as rows across the height: where the
line passes from an element to its neighbour along the web, through an edge that runs
across the height (a transverse edge a little slanted, as in a skewed web whose ends
are not square to its length, or where the nodes of two split lines are a few mm
apart), both are one row. A row ends where the line crosses an edge running along the
web.

A web is a set of shell elements. Its plane is the best fit of its nodes (PCA). Its
length direction runs along its longest pair of opposite straight sides: boundary
edges are grouped by direction, near-parallel directions (a tapered web) into one
family, and the family with the most boundary length on the lesser of its two sides of
the web's centre wins. For a rectangular web that is its long sides; for a trapezoid
bracket its two parallel sides, even where the slanted side is longer. When that pair
is shorter than the distance between them, they are the web's ends (a tapered
bracket's wall and toe) and the length runs from one to the other, as the repair lays
the strips (along the longer extent). A notch in a strip does not tilt it. The height
direction is across, in the plane.

`cross_section_counts` is the counting rule and `web_axes` the directions; the mesh
stage (`mesher.checks.web_cross_sections`) calls both on the elements of each web's
strip faces, so the product's report and `shipcad score` count alike.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from .arrays import distinct

CROSS_SECTIONS_PER_WEB = 9
DEFAULT_ELEMENTS_ACROSS = 4

PARALLEL_TOLERANCE_RAD = 1e-3
"""Boundary edges whose directions differ by less than this are one side's direction
(mesh edges on one straight BREP edge agree to round-off)."""

POSITION_OFFSET = 1e-7
"""Each position is moved this share of the web's length, off the node lines of a
regular mesh."""


def cross_section_counts(points: np.ndarray, blocks, centre, length_axis, height_axis,
                         per_web: int = CROSS_SECTIONS_PER_WEB, excluded=None) -> list[int]:
    """Elements crossed by the line across the height at each of `per_web` evenly spaced
    positions along the length axis; a position whose crossed elements leave a gap in
    the height (an opening) is left out. `blocks`: connectivity arrays (E, k) of the
    web's elements (quads, trias); `excluded`: per block, a mask of elements (an
    opening's immediate band) whose crossing leaves the position out too."""
    return cross_section_counts_each(points, blocks, centre, length_axis, height_axis, per_web, [excluded])[0]


def cross_section_counts_each(points: np.ndarray, blocks, centre, length_axis, height_axis,
                              per_web: int = CROSS_SECTIONS_PER_WEB, excluded_each=(None,)) -> list[list[int]]:
    """`cross_section_counts` once for each entry of `excluded_each` (its `excluded`), the
    lines and what they cross worked out once for all."""
    excluded_each = [[np.zeros(len(b), dtype=bool) for b in blocks] if x is None else x for x in excluded_each]
    kept = [k for k, b in enumerate(blocks) if len(b)]
    blocks = [np.asarray(blocks[k], dtype=np.int64) for k in kept]
    outs = [[np.asarray(x[k], dtype=bool) for k in kept] for x in excluded_each]
    if not blocks:
        return [[] for _ in outs]
    centre = np.asarray(centre, dtype=float)
    local = []
    for conn in blocks:
        p = points[conn] - centre
        local.append((np.einsum("ekj,j->ek", p, length_axis), np.einsum("ekj,j->ek", p, height_axis)))
    u0 = min(float(u.min()) for u, _ in local)
    u1 = max(float(u.max()) for u, _ in local)
    if u1 - u0 <= 0:
        return [[] for _ in outs]
    at = u0 + (u1 - u0) * np.arange(1, per_web + 1) / (per_web + 1) + POSITION_OFFSET * (u1 - u0)
    positions, lows, highs, steeps = [], [], [], []
    banded = np.zeros((len(outs), per_web), dtype=bool)
    for b, (u, v) in enumerate(local):
        pos, lo, hi, elem, steep = _crossed_intervals(u, v, at)
        for k, out in enumerate(outs):
            banded[k, pos[out[b][elem]]] = True
        positions.append(pos)
        lows.append(lo)
        highs.append(hi)
        steeps.append(steep)
    pos, lo, hi = np.concatenate(positions), np.concatenate(lows), np.concatenate(highs)
    steep = np.concatenate(steeps)
    gap = max(1e-3, 1e-6 * (u1 - u0))
    order = np.lexsort((hi, lo, pos))
    pos, lo, hi, steep = pos[order], lo[order], hi[order], steep[order]
    counted: list[tuple[int, int]] = []  # (position, count) of the positions with a count
    starts = np.searchsorted(pos, np.arange(per_web + 1))
    for k in range(per_web):
        a, b = lo[starts[k]:starts[k + 1]], hi[starts[k]:starts[k + 1]]
        if not len(a) or banded[:, k].all():
            continue
        reach = np.maximum.accumulate(b)
        if np.any(a[1:] > reach[:-1] + gap):
            continue  # through an opening
        # each transverse edge crossed inside the web joins the two elements sharing it into one row
        counted.append((k, int(len(a) - int(steep[starts[k]:starts[k + 1]].sum()) // 2)))
    return [[n for k, n in counted if not banded[j, k]] for j in range(len(outs))]


def _crossed_intervals(u: np.ndarray, v: np.ndarray, at: np.ndarray):
    """For elements with node coordinates u (along) and v (across the height), (E, k),
    and positions `at`: per element a position strictly inside its u-range crosses,
    the position's index and the height interval the line covers in the element
    (where its edges cross the line, or a node lies on it), the element, and how many
    of the element's edges the line crosses that run across the height (closer to the
    height direction than to the length)."""
    lo_u, hi_u = u.min(axis=1), u.max(axis=1)
    elem, p = np.nonzero((lo_u[:, None] < at) & (hi_u[:, None] > at))
    if not len(elem):
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
    x = at[p][:, None]
    ua, va = u[elem], v[elem]
    ub, vb = np.roll(ua, -1, axis=1), np.roll(va, -1, axis=1)
    strict = (ua - x) * (ub - x) < 0
    on_node = ua == x
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (x - ua) / (ub - ua)
    value = np.where(strict, va + t * (vb - va), va)
    taken = strict | on_node
    keep = taken.sum(axis=1) >= 2
    lo = np.where(taken, value, np.inf).min(axis=1)
    hi = np.where(taken, value, -np.inf).max(axis=1)
    steep = (strict & (np.abs(vb - va) > np.abs(ub - ua))).sum(axis=1)
    return p[keep], lo[keep], hi[keep], elem[keep], steep[keep]


def web_axes(points: np.ndarray, blocks):
    """(centre, length axis, height axis) of a web from its elements, or None when they
    span no plane. The length axis runs along the web's longest pair of opposite
    straight sides (`_length_angle`); the height axis is across it, in the plane. The
    length axis's sign is fixed (largest component positive) so that element and node
    order do not change it."""
    blocks = [np.asarray(b, dtype=np.int64) for b in blocks if len(b)]
    if not blocks:
        return None
    nodes = points[distinct(np.concatenate([b.ravel() for b in blocks]))]
    centre = nodes.mean(axis=0)
    _, s, vt = np.linalg.svd(nodes - centre, full_matrices=False)
    if len(s) < 2 or s[1] <= 1e-12 * max(s[0], 1e-300):
        return None
    e1 = vt[0]
    normal = np.cross(vt[0], vt[1])
    normal /= np.linalg.norm(normal)
    e2 = np.cross(normal, e1)
    edges = _boundary_edges(blocks)
    if len(edges):
        a, b = points[edges[:, 0]] - centre, points[edges[:, 1]] - centre
        plane = np.column_stack([e1, e2])
        angle = _length_angle(a @ plane, b @ plane)
    else:
        angle = 0.0
    length = np.cos(angle) * e1 + np.sin(angle) * e2
    length /= np.linalg.norm(length)
    if length[np.argmax(np.abs(length))] < 0:
        length = -length
    return centre, length, np.cross(normal, length)


TAPER_RAD = np.radians(3.0)
"""Sides closer to parallel than this are one family (a tapered web's two long sides)."""


def _boundary_edges(blocks) -> np.ndarray:
    """Edges (sorted node pairs) used by exactly one of the elements."""
    pairs = np.concatenate([np.stack([b, np.roll(b, -1, axis=1)], axis=2).reshape(-1, 2) for b in blocks])
    pairs = np.sort(pairs, axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    n = int(pairs.max()) + 1 if len(pairs) else 1
    keys, counts = np.unique(pairs[:, 0] * n + pairs[:, 1], return_counts=True)
    once = keys[counts == 1]
    return np.column_stack([once // n, once % n])


def _angle_between(a, b):
    d = np.abs(np.mod(a - b, np.pi))
    return np.minimum(d, np.pi - d)


def _length_angle(a: np.ndarray, b: np.ndarray) -> float:
    """The length direction (angle in the plane) of a web whose boundary edges run from
    `a` to `b` (2-D, centred on the web): boundary edges are grouped by direction
    (within PARALLEL_TOLERANCE_RAD), directions within TAPER_RAD of each other form a
    family, and the family with the most boundary length on the lesser of its two sides
    of the centre wins (a web's two long sides, a bracket's two parallel sides, rather
    than one long slanted edge), then the one with the most in all, then the smallest
    angle; the answer is its length-weighted mean direction."""
    d = b - a
    weight = np.linalg.norm(d, axis=1)
    angle = np.mod(np.arctan2(d[:, 1], d[:, 0]), np.pi)  # a direction, not a sense
    mid = (a + b) / 2
    order = np.argsort(angle, kind="stable")
    angle, weight, mid = angle[order], weight[order], mid[order]
    cluster = np.concatenate([[0], np.cumsum(np.diff(angle) > PARALLEL_TOLERANCE_RAD)])
    n = int(cluster[-1]) + 1
    if n > 1 and angle[0] + np.pi - angle[-1] <= PARALLEL_TOLERANCE_RAD:
        cluster[cluster == n - 1] = 0  # 179.99 deg is 0 deg
        n -= 1
    totals = np.bincount(cluster, weights=weight, minlength=n)
    doubled = 2 * angle  # directions: average doubled angles, halve the mean
    means = 0.5 * np.arctan2(np.bincount(cluster, weight * np.sin(doubled), n),
                             np.bincount(cluster, weight * np.cos(doubled), n))
    family = _angle_between(means[:, None], means[None, :]) <= TAPER_RAD  # (candidate, cluster)
    members = family[:, cluster]  # (candidate, edge)
    w = members * weight
    mean = 0.5 * np.arctan2(w @ np.sin(doubled), w @ np.cos(doubled))
    offset = np.outer(-np.sin(mean), mid[:, 0]) + np.outer(np.cos(mean), mid[:, 1])
    lesser = np.minimum(np.where(offset > 0, w, 0).sum(axis=1), np.where(offset < 0, w, 0).sum(axis=1))
    best = np.lexsort((np.mod(mean, np.pi), -np.round(family @ totals, 6), -np.round(lesser, 6)))[0]
    on_family = members[best]
    separation = float(offset[best, on_family].max() - offset[best, on_family].min()) if on_family.any() else 0.0
    if lesser[best] < separation:
        # the pair is shorter than the distance between them: they are the web's ends (a
        # tapered bracket's wall and toe), and the strips run from one to the other, as
        # the repair lays them (along the longer extent)
        return float(mean[best] + np.pi / 2)
    return float(mean[best])


def summarize_counts(per_web_counts: dict, rule: int, checked_webs: int | None = None) -> dict:
    """The cross-section summary (the product's `scores.web_cross_sections` keys) of
    `{web: [count per position]}` for the webs checked, in web order."""
    counts: Counter = Counter()
    exact_everywhere, off_rule = 0, []
    for web, web_counts in per_web_counts.items():
        counts.update(web_counts)
        if web_counts and all(c == rule for c in web_counts):
            exact_everywhere += 1
        elif web_counts:
            off_rule.append({"web": web, "counts": list(web_counts)})
    total = sum(counts.values())
    return {
        "rule": rule,
        "webs": len(per_web_counts) if checked_webs is None else checked_webs,
        "webs_exact_everywhere": exact_everywhere,
        "cross_sections": total,
        "exact": counts.get(rule, 0),
        "share_exact": (counts.get(rule, 0) / total) if total else None,
        "histogram": {str(c): n for c, n in sorted(counts.items())},
        "max_across": max(counts) if counts else None,
        "webs_off_rule": off_rule[:20],
    }


def group_elements(labels: np.ndarray, wanted) -> dict:
    """{label: element indices (ascending)} for each label in `wanted`, in one sort."""
    labels = np.asarray(labels)
    wanted = sorted(set(wanted))
    if not len(labels) or not wanted:
        return {w: np.zeros(0, np.int64) for w in wanted}
    order = np.argsort(labels, kind="stable")
    ordered = labels[order]
    lo = np.searchsorted(ordered, wanted, side="left")
    hi = np.searchsorted(ordered, wanted, side="right")
    return {w: order[a:b] for w, a, b in zip(wanted, lo, hi)}


def web_cross_sections(points, quads, trias, quad_web, tria_web, names=None,
                       rule: int = DEFAULT_ELEMENTS_ACROSS, per_web: int = CROSS_SECTIONS_PER_WEB) -> dict:
    """Elements across each web, from the mesh alone. `quad_web` (Q,) / `tria_web` (T,):
    each element's web number (-1: on no web); `names[number]` is how a web is named
    in the result (default: its number). Returns `summarize_counts`' figures plus
    `per_web` ({web: counts per position}) and `not_checked` (webs spanning no plane)."""
    points = np.asarray(points, dtype=float)
    quads = np.asarray(quads, dtype=np.int64).reshape(-1, 4)
    trias = np.asarray(trias, dtype=np.int64).reshape(-1, 3)
    quad_web = np.asarray(quad_web, dtype=np.int64).reshape(-1)
    tria_web = np.asarray(tria_web, dtype=np.int64).reshape(-1)
    numbers = set(distinct(np.concatenate([quad_web, tria_web])).tolist()) - {-1}
    q_of, t_of = group_elements(quad_web, numbers), group_elements(tria_web, numbers)
    found, not_checked = {}, []
    for web in sorted(numbers):
        name = names[web] if names is not None else web
        blocks = [b for b in (quads[q_of[web]], trias[t_of[web]]) if len(b)]
        axes = web_axes(points, blocks)
        if axes is None:
            not_checked.append(name)
            continue
        found[name] = cross_section_counts(points, blocks, *axes, per_web=per_web)
    summary = summarize_counts(found, rule)
    summary["per_web"] = found
    summary["not_checked"] = not_checked
    return summary
