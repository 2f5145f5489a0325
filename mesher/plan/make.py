"""`make_plan`: the manifest and the BREP's topology -> `MeshPlan`, keyed by manifest indices.

The steps, each a small function returning what it found:

1. `embedded_entities`: the edges and vertices each face must follow.
2. `sizes.size_rule`, `sizes.face_sizes`: the global and per-face target sizes.
3. `structured_candidates`: four-cornered faces (web strips, and with
   transfinite="all" the others whose outline is good enough).
4. `natural_counts`: the count each candidate edge would get on its own.
5. `settle_counts`: `counts.solve_counts` until no patch has to be dropped; then
   `aligned_far_sides` raises the far sides of notched strips to counts with nodes at
   their ligaments' ends, where no free face shares them, and the counts are settled again.
6. `notched_counts`: exact counts on notched strips left free (where their far sides are aligned).
7. `vertex_sizes`: the point sizes (the smallest target of the faces around).
8. `algorithm_classes`: per face "structured", "web", "skewed" or "free".
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..manifest import Manifest
from .counts import FAN_SEGMENTS, CountProblem, notched_divisions, solve_counts
from .settings import PlanSettings
from .sizes import (aligned_count, face_sizes, ligament_aligned, ligament_ends, ligament_heights, notch_counts,
                    size_rule)
from .structured import Patch, face_layout, notch_layout_of, steep_opening_edge
from .topology import Topology

MAX_DROP_ROUNDS = 50

ALGORITHM_CLASSES = ("structured", "free", "skewed", "web")


@dataclass
class MeshPlan:
    size: float
    """The global target element size."""
    size_source: str
    face_sizes: dict[int, float]
    """Face -> target element size."""
    vertex_sizes: dict[int, float]
    """Vertex -> mesh size at it (every manifest vertex)."""
    embedded_edges: dict[int, list[int]]
    """Face -> edges inside it that the mesh must follow (faces with none left out)."""
    embedded_vertices: dict[int, list[int]]
    divisions: dict[int, int]
    """Edge -> exact number of segments (the manifest's rule and the structured faces' counts)."""
    structured: list[Patch]
    """The faces meshed structured, in face order, with their corners."""
    algorithm: dict[int, str]
    """Face -> one of `ALGORITHM_CLASSES`."""
    order: list[int]
    """Faces in meshing order (the manifest's `order`, then index)."""
    relocated: list[int] = field(default_factory=list)
    """The faces whose inner nodes are moved after meshing, towards square corners
    (`mesher.relocate`; the setting `relocate`)."""
    notes: list[str] = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        # made with the plan, not on the first question: the face groups' children, forked
        # before this process asks, would each make it again (30 x 30 grid: 0.09 s a child)
        self._patches = {p.face: p for p in self.structured}

    def patch_of(self, face: int) -> Patch | None:
        """The structured patch of `face`, or None."""
        return self._patches.get(face)

    _patches: dict[int, Patch] = field(default_factory=dict, repr=False, compare=False)


@dataclass
class Embedded:
    edges: dict[int, list[int]]
    vertices: dict[int, list[int]]
    notes: list[str]


def make_plan(manifest: Manifest, topology: Topology, settings: PlanSettings | None = None,
              size: float | None = None) -> MeshPlan:
    """The plan for meshing `manifest`'s BREP (`size`: the caller's global size, if any)."""
    settings = settings or PlanSettings()
    embedded = embedded_entities(manifest, topology)
    h, source = size_rule(manifest, settings, size, topology)
    fsize = face_sizes(manifest, topology, h, settings)
    divisions = {e.index: int(e.divisions) for e in manifest.edges if e.divisions}
    candidates = structured_candidates(manifest, topology, embedded, settings)
    length = {e: manifest.edge(e).length for s in candidates for side in s.sides for e in side}
    natural = natural_counts(manifest, topology, candidates, length, fsize, h, divisions, settings)
    settled = settle_counts(manifest, candidates, divisions, natural, length, settings)
    if settings.align_ligaments:
        aligned = aligned_far_sides(manifest, topology, settled, natural, length, settings)
        if aligned:
            natural = {**natural, **aligned}
            settled = settle_counts(manifest, candidates, divisions, natural, length, settings)
    structured = settled.structured
    settled.divisions.update(notched_counts(manifest, topology, structured, settled.divisions, natural, fsize, h,
                                            settings))
    vsize, n_narrow = vertex_sizes(manifest, topology, embedded, fsize, h, candidates, structured, length, settings)
    algorithm = algorithm_classes(manifest, {s.face for s in structured}, settings)

    topology.forget_worked_out()  # kept for this plan's steps only: the meshing process holds the topology on
    notes = list(embedded.notes)
    if settled.failed:
        notes.append(f"faces whose opposite sides could not be given equal node counts: {settled.failed}")
    return MeshPlan(
        size=h,
        size_source=source,
        face_sizes=fsize,
        vertex_sizes=vsize,
        embedded_edges=embedded.edges,
        embedded_vertices=embedded.vertices,
        divisions=dict(sorted(settled.divisions.items())),
        structured=structured,
        algorithm=algorithm,
        order=[f.index for f in sorted(manifest.faces, key=lambda f: (f.order, f.index))],
        relocated=relocated_faces(manifest, algorithm, structured, settled.divisions, settings),
        notes=notes,
        stats=plan_stats(manifest, h, source, embedded, fsize, settled, n_narrow, algorithm),
    )


RELOCATED_CLASSES = {"none": (), "free": ("free", "skewed"), "all": ("free", "skewed", "structured")}
"""The algorithm classes whose faces each `relocate` setting moves (never web strips: their
elements across the height are laid out by the plan)."""
RECTANGULAR_OUTLINE = 0.98
"""A structured face whose outline's eta is at least this is a rectangle, or nearly."""


def relocated_faces(manifest: Manifest, algorithm: dict[int, str], structured: list[Patch],
                    divisions: dict[int, int], settings: PlanSettings) -> list[int]:
    """The faces whose inner nodes are moved after meshing, in index order. Not a
    structured face one element across (no node inside), nor a structured rectangle
    whose grid is square, or nearly (`square_grid`): reading the grids' flanges to find
    nothing to move cost 13 s of CPU on 30 x 30."""
    classes = RELOCATED_CLASSES[settings.relocate]
    patches = {p.face: p for p in structured}

    def moved(f) -> bool:
        kind = algorithm[f.index]
        if f.role == "web_strip" or kind not in classes:
            return False
        if kind != "structured":
            return True
        patch = patches[f.index]
        if any(sum(divisions.get(e, 2) for e in side) <= 1 for side in patch.sides):
            return False  # one row of elements: no node inside to move
        return f.eta is None or f.eta < RECTANGULAR_OUTLINE or not square_grid(manifest, patch, divisions)

    return [f.index for f in sorted(manifest.faces, key=lambda f: f.index) if moved(f)]


def square_grid(manifest: Manifest, patch: Patch, divisions: dict[int, int], lean_limit: float = 10.0) -> bool:
    """Whether the transfinite grid of a rectangular `patch` is square or nearly: no grid
    line between opposite sides leans by more than `lean_limit` degrees, gmsh spacing
    each straight edge's nodes evenly (a line from a node on one side to its partner on
    the other leans by the offset between them over the distance across). Where one
    leans more (a side split by a web where the opposite one is not, or at another
    place), moving the nodes gains: deck_panel xi 87.9 -> 90.6."""
    pairs = patch.opposite_pairs()
    for (one, other), (across_a, across_b) in zip(pairs, pairs[::-1]):
        a, b = _node_places(manifest, one, divisions), _node_places(manifest, other, divisions)
        if a is None or b is None or len(a) != len(b):
            return False
        if not len(a):
            continue
        length = sum(manifest.edge(e).length for e in one)
        across = 0.5 * sum(manifest.edge(e).length for e in across_a + across_b)
        n = len(a)
        offset = max(abs(x - (1.0 - b[n - 1 - i])) for i, x in enumerate(a)) * length
        if math.degrees(math.atan2(offset, across)) > lean_limit:
            return False
    return True


def _node_places(manifest: Manifest, side: tuple[int, ...], divisions: dict[int, int]) -> list[float] | None:
    """The side's nodes as shares of its length, walking along it (in floats: a few
    dozen, where numpy's calls cost more); None where an edge has no exact count."""
    places, start = [], 0.0
    lengths = [manifest.edge(e).length for e in side]
    total = sum(lengths)
    for e, length in zip(side, lengths):
        if e not in divisions:
            return None
        n = divisions[e]
        places.extend([start + length * k / n for k in range(n)])
        start += length
    return [p / total for p in places[1:]]


def plan_stats(manifest: Manifest, h: float, source: str, embedded: "Embedded", fsize: dict[int, float],
               settled: "Settled", n_narrow: int, algorithm: dict[int, str]) -> dict:
    """The plan's figures for the report (keys in the order the report has always had)."""
    strips = [f.index for f in manifest.faces if f.role == "web_strip"]
    stats = {
        "size": h,
        "size_source": source,
        "embedded_edges": sum(len(v) for v in embedded.edges.values()),
        "embedded_vertices": sum(len(v) for v in embedded.vertices.values()),
        "face_size_min": float(min(fsize.values())) if fsize else None,
    }
    if settled.dropped_why:
        stats["structured_dropped_why"] = settled.dropped_why
    stats["structured_dropped"] = sorted(settled.dropped)
    stats["narrow_unstructured"] = n_narrow
    stats["web_strips"] = len(strips)
    stats["web_strips_structured"] = sum(1 for i in strips if algorithm[i] == "structured")
    stats["faces_structured"] = sum(1 for a in algorithm.values() if a == "structured")
    return stats


def embedded_entities(manifest: Manifest, topology: Topology) -> Embedded:
    """Per face the manifest's embedded edges (less those on its own boundary) and vertices."""
    out = Embedded({}, {}, [])
    for f in manifest.faces:
        boundary = set(topology.face_edges.get(f.index, []))
        inside = [e for e in f.embedded_edges if e not in boundary]
        skipped = len(f.embedded_edges) - len(inside)
        if skipped:
            out.notes.append(f"face {f.index}: {skipped} embedded edge(s) are already on its boundary; "
                             f"not embedded again")
        if inside:
            out.edges[f.index] = inside
        if f.embedded_vertices:
            out.vertices[f.index] = list(f.embedded_vertices)
    return out


def structured_candidates(manifest: Manifest, topology: Topology, embedded: Embedded,
                          settings: PlanSettings) -> list[Patch]:
    """Four-cornered faces with nothing embedded: web strips, and with transfinite="all"
    the other faces whose outline eta is at least `structured_min_eta`."""
    if settings.transfinite == "none":
        return []
    out = []
    for f in manifest.faces:
        if f.role != "web_strip" and settings.transfinite != "all":
            continue
        if f.index in embedded.edges or f.index in embedded.vertices:
            continue
        patch = face_layout(manifest, topology, f.index, settings.corner_angle, settings.notched_rows)
        if patch is None:
            continue
        if f.role != "web_strip" and f.eta is not None and f.eta < settings.structured_min_eta:
            continue
        out.append(patch)
    return out


def notched_counts(manifest: Manifest, topology: Topology, structured: list[Patch], divisions: dict[int, int],
                   natural: dict[int, float], fsize: dict[int, float], h: float,
                   settings: PlanSettings) -> dict[int, int]:
    """Exact counts for the free web strips notched by an opening with a straight side
    across the strip (`settings.notched_side_share`): `counts.notched_divisions`, from
    the candidates' natural counts (`natural_counts`: the ligament's rules) where an edge
    has one, else length / size."""
    done = {s.face for s in structured}
    notches, fans = [], {}
    for f in manifest.faces:
        if f.role != "web_strip" or f.index in done:
            continue
        patch = notch_layout_of(manifest, topology, f.index)
        fan = None if patch is None else gets_exact_counts(manifest, topology, patch, settings)
        if fan is not None:
            notches.append(patch)
            fans[f.index] = fan
    length = {e: manifest.edge(e).length for p in notches for side in p.sides for e in side}
    own = {e: natural.get(e, L / _edge_size(topology, fsize, e, h)) for e, L in length.items()}
    if settings.aligned_notches_only:
        notches = [p for p in notches if far_side_aligned(manifest, topology, p, divisions, own)]
    return notched_divisions(notches, divisions, own, length, fans)


def aligned_far_sides(manifest: Manifest, topology: Topology, settled: "Settled", natural: dict[int, float],
                      length: dict[int, float], settings: PlanSettings) -> dict[int, float]:
    """Far edge -> the count `sizes.aligned_count` gives it, for the straight ligaments
    of the notched web strips `notched_counts` gives exact counts to (a far side raised
    where the mesher then picks the counts round the opening measured worse: grid_4x4
    eta_bar 97.36 -> 97.04) whose far edge, at its settled count, is not aligned, where
    the count can change without touching a face meshed free: every face along the
    edges whose counts follow it (through the structured faces' opposite sides) is
    structured or a notched strip. Measured on deck_panel, where the far edges of its
    400 x 150 holes run on into free flanges and a free deck face, raising them cost
    eta_bar 0.5 and xi 3.2."""
    structured = {s.face for s in settled.structured}
    follows = _following_edges(settled.structured)
    answers: dict[tuple, bool] = {}

    def free_of_others(edge: int) -> bool:
        """Whether every face along the edges whose counts follow `edge`'s is structured or
        a notched strip; once per chain of such edges (one can run across the model)."""
        chain = follows.get(edge)
        key = ("chain", id(chain)) if chain is not None else ("edge", edge)  # the chains live in `follows`
        if key not in answers:
            faces = {g for x in (chain or (edge,)) for g in topology.edge_faces.get(x, [])}
            answers[key] = all(g in structured or notch_layout_of(manifest, topology, g) is not None for g in faces)
        return answers[key]

    out: dict[int, float] = {}
    for f in manifest.faces:
        if f.role != "web_strip" or f.index in structured:
            continue
        patch = notch_layout_of(manifest, topology, f.index)  # each face laid out once (`Topology.once`)
        if patch is None or gets_exact_counts(manifest, topology, patch, settings) is None:
            continue
        for e, (height, ends) in ligament_ends(manifest, topology, f.index).items():
            count = settled.divisions.get(e, max(1, int(round(natural.get(e, 1.0)))))
            if e not in length or ligament_aligned(length[e], count, height, ends):
                continue
            better = aligned_count(length[e], count, height, ends)
            if better == count:
                continue
            if free_of_others(e):
                out[e] = max(out.get(e, 0.0), float(better))
    return out


def _following_edges(patches: list[Patch]) -> dict[int, set[int]]:
    """Edge -> the edges whose counts a change of its count moves: those joined to it
    through the opposite sides of structured patches."""
    parent: dict[int, int] = {}

    def find(e: int) -> int:
        parent.setdefault(e, e)
        while parent[e] != e:
            parent[e] = parent[parent[e]]
            e = parent[e]
        return e

    for s in patches:
        for a, b in s.opposite_pairs():
            edges = list(a) + list(b)
            for e in edges[1:]:
                ra, rb = find(edges[0]), find(e)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    groups: dict[int, set[int]] = {}
    for e in list(parent):
        groups.setdefault(find(e), set()).add(e)
    return {e: groups[find(e)] for e in parent}


def gets_exact_counts(manifest: Manifest, topology: Topology, patch: Patch, settings: PlanSettings) -> int | None:
    """The fan (`counts.FAN_SEGMENTS`, or 0) a free notched strip's exact counts take, or
    None where the mesher keeps its own: a straight side across the strip
    (`notched_side_share`) takes the fan, no straight side across it (`smooth_notches`) none.
    Worked out once per patch and settings (`Topology.once`)."""
    key = (patch, settings.notched_side_share, settings.smooth_notches)
    return topology.once("exact counts", key, lambda: _exact_counts_fan(manifest, topology, patch, settings))


def _exact_counts_fan(manifest: Manifest, topology: Topology, patch: Patch, settings: PlanSettings) -> int | None:
    if steep_opening_edge(manifest, topology, patch, settings.notched_side_share):
        return FAN_SEGMENTS
    if settings.smooth_notches and not steep_opening_edge(manifest, topology, patch):
        return 0
    return None


def far_side_aligned(manifest: Manifest, topology: Topology, patch: Patch, divisions: dict[int, int],
                     natural: dict[int, float]) -> bool:
    """Whether the far side of a notched strip, at the count it has (or will get), puts a
    node just outside each end of every straight ligament (`sizes.ligament_aligned`);
    True where the strip has no straight ligament."""
    ends = ligament_ends(manifest, topology, patch.face)
    for e in patch.long_sides[1]:
        if e not in ends:
            continue
        height, at = ends[e]
        count = divisions.get(e, max(1, int(round(natural.get(e, 1.0)))))
        if not ligament_aligned(manifest.edge(e).length, count, height, at):
            return False
    return True


def _edge_size(topology: Topology, fsize: dict[int, float], edge: int, h: float) -> float:
    """The smallest target size of the faces around an edge (h for an edge on its own)."""
    faces = topology.edge_faces.get(edge)
    return min(fsize[f] for f in faces) if faces else h


def natural_counts(manifest: Manifest, topology: Topology, candidates: list[Patch], length: dict[int, float],
                   fsize: dict[int, float], h: float, divisions: dict[int, int],
                   settings: PlanSettings) -> dict[int, float]:
    """Edge -> length / size; on narrow structured faces (width below the element size)
    raised so that elements are at most `narrow_aspect` x the width long."""
    natural = {e: L / _edge_size(topology, fsize, e, h) for e, L in length.items()}
    if settings.ligament_aspect > 0:
        for f in manifest.faces:
            if f.role != "web_strip":
                continue
            for e, ligament in ligament_heights(manifest, topology, f.index).items():
                if e in natural and e not in divisions and ligament > 0:
                    natural[e] = max(natural[e], length[e] / (settings.ligament_aspect * ligament))
    if settings.notched_rows:
        for s in candidates:
            natural.update({e: n for e, n in notch_counts(manifest, s, natural).items() if e not in divisions})
    if settings.narrow_aspect <= 0:
        return natural
    for s in candidates:
        if manifest.face(s.face).role == "web_strip":
            continue
        for this, other in ((s.long_sides, s.height_sides), (s.height_sides, s.long_sides)):
            width = 0.5 * sum(length[e] for side in other for e in side)
            if width <= 0:
                continue
            for side in this:
                for e in side:
                    if e in divisions:
                        continue
                    if width < _edge_size(topology, fsize, e, h):
                        natural[e] = max(natural[e], length[e] / (settings.narrow_aspect * width))
    return natural


@dataclass
class Settled:
    structured: list[Patch]
    counts: dict[int, int]
    divisions: dict[int, int]
    """The exact divisions: the manifest's, as the solver left them (contradicting
    fixed counts on one class take the largest), and the structured faces' sides."""
    dropped: list[int]
    dropped_why: dict[int, str]
    failed: list[int]
    """Faces kept whose opposite sides still differ (left unstructured)."""


def settle_counts(manifest: Manifest, candidates: list[Patch], divisions: dict[int, int],
                  natural: dict[int, float], length: dict[int, float], settings: PlanSettings) -> Settled:
    """Solve the counts, drop the culprits (non-web faces first), solve again, until none."""
    patches = list(candidates)
    fixed = dict(divisions)
    dropped: list[int] = []
    why: dict[int, str] = {}
    for _ in range(MAX_DROP_ROUNDS):
        problem = CountProblem(
            patches=patches, fixed=fixed, natural=natural, length=length,
            inflation_limit=settings.inflation_limit, skew_limit=settings.skew_limit,
            aspect_limit=settings.aspect_limit,
            aspect_faces=frozenset(s.face for s in patches if manifest.face(s.face).role != "web_strip"),
        )
        solution = solve_counts(problem)
        # a class with contradicting fixed counts took the largest: the next round starts from it
        fixed.update({e: n for e, n in solution.counts.items() if e in fixed})
        solved = patches
        if not solution.culprits:
            break
        nonstrip = [c for c in solution.culprits if manifest.face(c[0]).role != "web_strip"]
        drop = nonstrip or solution.culprits
        dropped.extend(face for face, _ in drop)
        why.update(dict(drop))
        gone = {face for face, _ in drop}
        patches = [s for s in patches if s.face not in gone]
    ok, counts = solution.ok, solution.counts
    given_up = {face for face, _ in solution.culprits}  # only when the rounds ran out
    structured = [s for s in solved if ok[s.face] and s.face not in given_up]
    failed = sorted(s.face for s in solved if not ok[s.face])
    divisions_out = dict(fixed)
    divisions_out.update({e: counts[e] for s in structured for side in s.sides for e in side})
    return Settled(structured, counts, divisions_out, dropped, why, failed)


def vertex_sizes(manifest: Manifest, topology: Topology, embedded: Embedded, fsize: dict[int, float], h: float,
                 candidates: list[Patch], structured: list[Patch], length: dict[int, float],
                 settings: PlanSettings) -> tuple[dict[int, float], int]:
    """Vertex -> size: the smallest target of the faces it bounds or lies in (h where
    none); with `narrow_size`, narrow 4-sided faces left unstructured down to their
    width. Also how many such narrow faces there were."""
    vsize: dict[int, float] = {}

    def lower(v: int, size: float) -> None:
        vsize[v] = min(vsize.get(v, math.inf), size)

    ends = topology.edge_vertices
    for edges_of in (topology.face_edges, embedded.edges):
        for face, edges in edges_of.items():
            size = fsize[face]
            for e in edges:
                for v in ends[e]:
                    if size < vsize.get(v, math.inf):  # `lower`, inline: 30 x 30 grid, 500,000 times
                        vsize[v] = size
    for face, verts in embedded.vertices.items():
        for v in verts:
            lower(v, fsize[face])
    n_narrow = 0
    done = {s.face for s in structured}
    for s in candidates:
        if s.face in done or manifest.face(s.face).role == "web_strip":
            continue
        width = min(0.5 * sum(length[e] for side in sides for e in side) for sides in (s.long_sides, s.height_sides))
        if settings.narrow_size and 0 < width < fsize[s.face]:
            n_narrow += 1
            for e in topology.face_edges[s.face]:
                for v in topology.edge_vertices[e]:
                    lower(v, max(width, 1e-3))
    return {v.index: float(vsize.get(v.index, h)) for v in manifest.vertices}, n_narrow


def algorithm_classes(manifest: Manifest, structured: set[int], settings: PlanSettings) -> dict[int, str]:
    """Face -> "structured", else "web" for web strips, "skewed" for faces whose outline
    is poor (eta below `structured_min_eta`, or not a quad), "free" for the rest."""
    out = {}
    for f in manifest.faces:
        if f.index in structured:
            out[f.index] = "structured"
        elif f.role == "web_strip":
            out[f.index] = "web"
        elif f.eta is None or f.eta < settings.structured_min_eta:
            out[f.index] = "skewed"
        else:
            out[f.index] = "free"
    return out
