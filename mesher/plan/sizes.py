"""Element sizes: the global target (`size_rule`) and the per-face targets (`face_sizes`)."""
from __future__ import annotations

import math

import numpy as np

from ..manifest import Manifest
from .settings import PlanSettings
from .topology import Topology


def perimeter(manifest: Manifest, topology: Topology, face: int) -> float:
    return sum(manifest.edge(e).length for e in topology.face_edges.get(face, []))


def typical_width(manifest: Manifest, topology: Topology, quantile: float = 0.25) -> float | None:
    """Area-weighted `quantile` of 2 area / perimeter over the non-web faces."""
    w, a = [], []
    for f in manifest.faces:
        if f.role == "web_strip" or f.area <= 0:
            continue
        per = perimeter(manifest, topology, f.index)
        if per <= 0:
            continue
        w.append(2.0 * f.area / per)
        a.append(f.area)
    if not w:
        return None
    w, a = np.asarray(w), np.asarray(a)
    o = np.argsort(w, kind="stable")
    cum = np.cumsum(a[o]) / a.sum()
    return float(w[o][min(int(np.searchsorted(cum, quantile)), len(w) - 1)])


def size_rule(manifest: Manifest, settings: PlanSettings, size: float | None = None,
              topology: Topology | None = None) -> tuple[float, str]:
    """The global target element size and where it comes from (`size`: the caller's own)."""
    if size:
        return float(size), "option"
    rule = settings.size_rule
    if rule is not None:
        h = float(manifest.sizes.target_size) * float(rule)
        source = f"manifest target x {rule}"
    else:
        h, source = float(manifest.sizes.target_size), "manifest target"
    frac = settings.width_fraction
    if topology is not None and frac > 0:
        w = typical_width(manifest, topology)
        if w is not None and frac * w < h:
            h = max(frac * w, float(manifest.sizes.min_size or 0.0))
            source += f", capped at {frac} x typical plate width {w:.0f}"
    return h, source


def face_sizes(manifest: Manifest, topology: Topology, h: float, settings: PlanSettings) -> dict[int, float]:
    """Face -> target size: web strips min(h, strip_aspect x strip height), other faces
    scaled with the manifest's own per-face target."""
    scale = h / float(manifest.sizes.target_size) if manifest.sizes.target_size else 1.0
    return {f.index: (_strip_size(manifest, topology, f, h, settings) if f.role == "web_strip"
                      else _plate_size(f, scale, settings))
            for f in manifest.faces}


def _strip_size(manifest: Manifest, topology: Topology, face, h: float, settings: PlanSettings) -> float:
    edges = [manifest.edge(e) for e in topology.face_edges[face.index]]
    heights = [e.length for e in edges if "web_height" in e.roles]
    # a few heights (numpy's mean sums fewer than 8 in order too, and its call costs more)
    strip = (sum(heights) / len(heights) if len(heights) < 8 else float(np.mean(heights))) if heights \
        else face.target_size
    size = min(h, settings.strip_aspect * strip)
    if settings.notched_size > 0 and any("opening" in e.roles for e in edges):
        # a strip notched by an opening: its ligaments are narrow
        per = sum(e.length for e in edges)
        if per > 0:
            size = min(size, settings.notched_size * 2.0 * face.area / per)
    return size


def ligament_heights(manifest: Manifest, topology: Topology, face: int) -> dict[int, float]:
    """How narrow a web strip notched by an opening gets: for each of the strip's
    straight edges that do not touch the opening (its far long edge), the least distance
    from the opening's edges (their ends and midpoints) to it. Empty for a strip no
    opening cuts. The elements along the ligament run the length of that edge, so their
    count follows it."""
    return {e: float(np.min(d)) for e, (d, _t, _ends) in _far_edge_projections(manifest, topology, face).items()}


def ligament_ends(manifest: Manifest, topology: Topology, face: int,
                  closeness: float = 0.05) -> dict[int, tuple[float, list[tuple[float, int]]]]:
    """Where the ligaments of a notched web strip begin and end, seen from its far edge:
    far edge -> (ligament height g, [(t, way)]), t the distance along the edge (from its
    first vertex) of each opening vertex at the ligament's height (within `closeness` x
    g: the ends of the opening's straight side along the far edge), way +1 where the
    ligament runs on in +t from it, -1 where in -t. Empty where no vertex is that close
    (a round opening's nearest point is inside an arc)."""
    out = {}
    for e, (dist, along, ends) in _far_edge_projections(manifest, topology, face).items():
        g = float(np.min(dist))
        if g <= 0:
            continue
        near = [(float(t), v) for d, t, v in zip(dist, along, ends) if v is not None and d <= g * (1 + closeness)]
        if len(near) < 2:
            continue  # one point: no straight side along the far edge
        middle = 0.5 * (min(t for t, _ in near) + max(t for t, _ in near))
        out[e] = (g, [(t, 1 if t < middle else -1) for t, _ in sorted(near)])
    return out


def _far_edge_projections(manifest: Manifest, topology: Topology, face: int):
    """For each straight far edge of a notched web strip (not touching the opening, not a
    height edge): (distance to it, position along it, vertex or None) of the opening's
    edge ends and midpoints. Worked out once per face (`Topology.once`)."""
    return topology.once("far edge projections", face, lambda: _project_on_far_edges(manifest, topology, face))


def _project_on_far_edges(manifest: Manifest, topology: Topology, face: int):
    edges = [manifest.edge(e) for e in topology.face_edges.get(face, [])]
    opening = [e for e in edges if "opening" in e.roles]
    if not opening:
        return {}
    on_opening = sorted({v for e in opening for v in topology.edge_vertices.get(e.index, ())})
    points = [manifest.vertex(v).xyz for v in on_opening] + [e.midpoint for e in opening]
    which = list(on_opening) + [None] * len(opening)
    points = np.asarray(points, dtype=float)
    out = {}
    for e in edges:
        ends = topology.edge_vertices.get(e.index, ())
        if "opening" in e.roles or "web_height" in e.roles or len(ends) != 2 or set(on_opening) & set(ends):
            continue
        a, b = (np.asarray(manifest.vertex(v).xyz, dtype=float) for v in ends)
        ab = b - a
        if float(ab @ ab) <= 0 or abs(np.linalg.norm(ab) - e.length) > 1e-3 * e.length:
            continue  # not a straight edge
        t = np.clip((points - a) @ ab / float(ab @ ab), 0.0, 1.0)
        dist = np.linalg.norm(points - (a + t[:, None] * ab), axis=1)
        out[e.index] = (dist, t * float(np.linalg.norm(ab)), which)
    return out


ALIGN_TRIES = 3
"""How many counts above the ligament's own `aligned_count` tries."""
ALIGN_SLACK = 0.01
"""A node this share of the ligament's height beyond the interval `ligament_aligned` asks
for still counts (a node exactly at 45 degrees from the end is a common case)."""


def aligned_count(length: float, count: int, height: float, ends: list[tuple[float, int]],
                  tries: int = ALIGN_TRIES) -> int:
    """The least count from `count` up (at most `tries` more) that `ligament_aligned`;
    `count` where none is."""
    for n in range(count, count + tries + 1):
        if ligament_aligned(length, n, height, ends):
            return n
    return count


def ligament_aligned(length: float, count: int, height: float, ends: list[tuple[float, int]]) -> bool:
    """Whether `count` even segments of a far edge `length` long put a node within `height`
    outside each ligament end (`ligament_ends`): the element from the far edge to the end
    then takes at most 135 degrees of the 180 to 270 the material has round the opening's
    corner there, the element along the ligament the rest.

    Measured on deck_panel's 400 x 150 holes (ligament 33 mm, far edge 600 mm): 7
    segments (86 mm) put the nodes 21 mm inside the ligament's ends, and with exact
    counts the element from the far edge to the end took 167.7 degrees; 8 (75 mm) put
    them at the ends and the largest angle there was 135."""
    if count < 1 or length <= 0:
        return False
    step, slack = length / count, ALIGN_SLACK * height
    for t, way in ends:
        lo, hi = (t - height, t) if way > 0 else (t, t + height)
        k = math.ceil((lo - slack) / step)
        if not (0 < k < count and k * step <= hi + slack):
            return False
    return True


def _plate_size(face, scale: float, settings: PlanSettings) -> float:
    size = face.target_size * scale
    if face.eta is None or face.eta < settings.skewed_eta:
        size *= settings.skewed_size
    return size


def notch_counts(manifest: Manifest, patch, natural: dict[int, float]) -> dict[int, float]:
    """Natural counts for the opening's edges of a notched strip meshed as one row
    (`structured.notch_layout`): each element faces one segment of the far side, so the
    opening's edges share what the far side's count leaves after the split-line pieces
    beside the opening, in proportion to their lengths (one at least each). On their own
    (length / size) they would refine the whole row: the way round the opening is longer
    than the far side. `natural`: edge -> length / size. Empty for any other patch."""
    inner, outer = patch.long_sides
    hole = [e for e in inner if "opening" in manifest.edge(e).roles]
    if not hole or any("opening" in manifest.edge(e).roles for e in outer):
        return {}
    pieces = [e for e in inner if e not in hole]
    n_outer = sum(max(1, round(natural.get(e, 1.0))) for e in outer)
    n_pieces = sum(max(1, round(natural.get(e, 1.0))) for e in pieces)
    n_hole = max(len(hole), n_outer - n_pieces)
    total = sum(manifest.edge(e).length for e in hole)
    if total <= 0:
        return {}
    return {e: max(1.0, n_hole * manifest.edge(e).length / total) for e in hole}
