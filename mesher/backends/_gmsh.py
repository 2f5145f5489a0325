"""What the gmsh backends share: import, entity matching, constraints, extraction.

The steps:

1. `import_brep`: ``gmsh.model.occ.importShapes(path, highestDimOnly=False)`` with
   every OCC healing option off, so that gmsh's entities are the BREP's own.
2. `match_entities`: gmsh numbers entities like the manifest (TopExp::MapShapes);
   this is verified entity by entity (faces: centre of mass, edges: the point at
   mid-parameter, vertices: coordinates) and, where the order differs, the
   entities are matched by nearest point (unique, within a tolerance) or
   `EntityMatchError` is raised.
3. `apply_constraints`: embedded edges / vertices, sizes, exact divisions, and
   web strips as transfinite n x 1 quad strips (the long sides of each strip get
   equal node counts).
4. `generate`: the 2D mesh with the given options; an option that fails (e.g.
   full-quad recombination on odd boundaries) falls back to simple recombination.
5. `extract`: gmsh's mesh -> `ShellMesh` (compact deterministic numbering,
   consistent orientation per face, groups, beams, response points, imprint lines).
"""
from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..manifest import Manifest
from ..mesh import Group, ShellMesh
from . import EntityMatchError, MeshingError, MeshOptions, MeshResult

HEALING_OFF = (
    "Geometry.OCCFixDegenerated",
    "Geometry.OCCFixSmallEdges",
    "Geometry.OCCFixSmallFaces",
    "Geometry.OCCSewFaces",
    "Geometry.OCCMakeSolids",
)


# ----------------------------------------------------------------------------- session
class Session:
    """gmsh initialised for one meshing run (finalised on exit if we started it)."""

    def __init__(self, threads: int = 1):
        self.threads = max(1, int(threads))
        self.started = False

    def __enter__(self):
        import gmsh

        self.gmsh = gmsh
        if not gmsh.isInitialized():
            gmsh.initialize([], readConfigFiles=False, run=False, interruptible=False)
            self.started = True
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 2)
        gmsh.logger.start()
        gmsh.model.add("mesher")
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.MaxNumThreads1D", 1)
        gmsh.option.setNumber("Mesh.MaxNumThreads2D", self.threads)
        gmsh.option.setNumber("Mesh.RandomSeed", 1)
        for name in HEALING_OFF:
            gmsh.option.setNumber(name, 0)
        return self

    def log(self) -> list[str]:
        return list(self.gmsh.logger.get())

    def __exit__(self, *exc):
        gmsh = self.gmsh
        try:
            gmsh.logger.stop()
            gmsh.model.remove()
        finally:
            if self.started:
                gmsh.finalize()
        return False


# ----------------------------------------------------------------------------- import + matching
def import_brep(brep_path: str | Path) -> None:
    import gmsh

    path = Path(brep_path)
    if not path.is_file():
        raise MeshingError(f"{path}: no such BREP file")
    try:
        gmsh.model.occ.importShapes(str(path), highestDimOnly=False)
        gmsh.model.occ.synchronize()
    except Exception as exc:  # gmsh raises plain Exception
        raise MeshingError(f"{path}: gmsh cannot import the BREP: {_one_line(exc)}") from None


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _nearest(a: np.ndarray, b: np.ndarray, chunk: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """For each row of a: index of the nearest row of b and its distance (chunked)."""
    idx = np.empty(len(a), dtype=np.int64)
    dist = np.empty(len(a))
    bb = np.einsum("ij,ij->i", b, b)
    for s in range(0, len(a), chunk):
        x = a[s : s + chunk]
        d2 = np.einsum("ij,ij->i", x, x)[:, None] + bb[None, :] - 2.0 * x @ b.T
        k = np.argmin(d2, axis=1)
        idx[s : s + chunk] = k
        dist[s : s + chunk] = np.linalg.norm(x - b[k], axis=1)
    return idx, dist


def match_points(kind: str, tags: list[int], got: np.ndarray, want: np.ndarray, tol: float) -> tuple[dict[int, int], int]:
    """gmsh tag -> manifest index (1-based); also the number of entities out of order."""
    if len(got) != len(want):
        raise EntityMatchError(
            f"the BREP has {len(got)} {kind}s, the manifest lists {len(want)}: the manifest does not describe this BREP"
        )
    if len(got) == 0:
        return {}, 0
    order = np.array(tags, dtype=np.int64) - 1
    if order.min() >= 0 and order.max() < len(want) and len(np.unique(order)) == len(order):
        dev = np.linalg.norm(got - want[order], axis=1)
        if np.all(dev <= tol):
            return {int(t): int(t) for t in tags}, 0
    idx, dist = _nearest(got, want)
    bad = np.nonzero(dist > tol)[0]
    if len(bad):
        i = int(bad[0])
        raise EntityMatchError(
            f"gmsh {kind} {tags[i]} at {np.round(got[i], 3).tolist()} matches no manifest {kind} "
            f"(nearest: {kind} {int(idx[i]) + 1} at {dist[i]:.3g} > {tol:.3g}); {len(bad)} unmatched"
        )
    if len(np.unique(idx)) != len(idx):
        vals, counts = np.unique(idx, return_counts=True)
        k = int(vals[counts > 1][0])
        raise EntityMatchError(f"several gmsh {kind}s match manifest {kind} {k + 1}: the match is ambiguous")
    mapping = {int(t): int(k) + 1 for t, k in zip(tags, idx)}
    moved = sum(1 for t, k in mapping.items() if t != k)
    return mapping, moved


@dataclass
class Model:
    """The gmsh model's entities in manifest terms."""

    manifest: Manifest
    face_tag: dict[int, int] = field(default_factory=dict)  # manifest index -> gmsh tag
    edge_tag: dict[int, int] = field(default_factory=dict)
    vertex_tag: dict[int, int] = field(default_factory=dict)
    tag_face: dict[int, int] = field(default_factory=dict)  # gmsh tag -> manifest index
    tag_edge: dict[int, int] = field(default_factory=dict)
    tag_vertex: dict[int, int] = field(default_factory=dict)
    curve_ends: dict[int, tuple[int, ...]] = field(default_factory=dict)
    face_curves: dict[int, list[int]] = field(default_factory=dict)  # gmsh face tag -> boundary curve tags
    curve_faces: dict[int, list[int]] = field(default_factory=dict)


def match_entities(manifest: Manifest, messages: list[str]) -> Model:
    import gmsh

    pts = np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 1.0
    tol = max(1e-6 * diag, 1e-4, 0.05 * float(manifest.tolerance or 0.0))
    model = Model(manifest)

    faces = [t for _, t in gmsh.model.getEntities(2)]
    got = np.array([gmsh.model.occ.getCenterOfMass(2, t) for t in faces], dtype=float).reshape(-1, 3)
    want = np.array([f.centroid for f in manifest.faces], dtype=float).reshape(-1, 3)
    model.tag_face, moved_f = match_points("face", faces, got, want, tol)

    edges = [t for _, t in gmsh.model.getEntities(1)]
    mids = []
    for t in edges:
        lo, hi = gmsh.model.getParametrizationBounds(1, t)
        mids.append(gmsh.model.getValue(1, t, [0.5 * (lo[0] + hi[0])]))
    got = np.array(mids, dtype=float).reshape(-1, 3)
    want = np.array([e.midpoint for e in manifest.edges], dtype=float).reshape(-1, 3)
    model.tag_edge, moved_e = match_points("edge", edges, got, want, tol)

    verts = [t for _, t in gmsh.model.getEntities(0)]
    got = np.array([gmsh.model.getValue(0, t, []) for t in verts], dtype=float).reshape(-1, 3)
    model.tag_vertex, moved_v = match_points("vertex", verts, got, pts, tol)

    for what, n in (("faces", moved_f), ("edges", moved_e), ("vertices", moved_v)):
        if n:
            messages.append(f"{n} {what} of the BREP are not in manifest order in gmsh; matched by position")
    model.face_tag = {i: t for t, i in model.tag_face.items()}
    model.edge_tag = {i: t for t, i in model.tag_edge.items()}
    model.vertex_tag = {i: t for t, i in model.tag_vertex.items()}

    for t in edges:
        _, down = gmsh.model.getAdjacencies(1, t)
        model.curve_ends[t] = tuple(int(v) for v in down)
    for t in faces:
        _, down = gmsh.model.getAdjacencies(2, t)
        model.face_curves[t] = [int(c) for c in down]
        for c in down:
            model.curve_faces.setdefault(int(c), []).append(t)
    return model


# ----------------------------------------------------------------------------- sizes
SIZE_FACTOR = 1.15
"""Global size = manifest target x this (the manifest's target is the legacy
DistancesForMeshSize max; structured faces and strips keep elements near it) ..."""

WIDTH_FRACTION = 0.3
"""... but at most this fraction of the typical plate width (the area-weighted 25th
percentile of 2 x area / perimeter over the non-web faces): models made of small or
narrow plates need several elements across them for the interior to recover from
skewed corners."""


def typical_width(model: "Model", quantile: float = 0.25) -> float | None:
    """Area-weighted `quantile` of 2 area / perimeter over the non-web faces."""
    man = model.manifest
    w, a = [], []
    for f in man.faces:
        if f.role == "web_strip" or f.area <= 0:
            continue
        ft = model.face_tag[f.index]
        per = sum(man.edge(model.tag_edge[c]).length for c in model.face_curves.get(ft, []))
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


def size_rule(manifest: Manifest, options: MeshOptions, model: "Model | None" = None) -> tuple[float, str]:
    """The global target element size and where it comes from."""
    if options.size:
        return float(options.size), "option"
    rule = options.extra.get("size_rule", SIZE_FACTOR)
    if isinstance(rule, (int, float)) and not isinstance(rule, bool):
        h = float(manifest.sizes.target_size) * float(rule)
        source = f"manifest target x {rule}"
    else:
        h, source = float(manifest.sizes.target_size), "manifest target"
    frac = float(options.extra.get("width_fraction", WIDTH_FRACTION))
    if model is not None and frac > 0:
        w = typical_width(model)
        if w is not None and frac * w < h:
            h = max(frac * w, float(manifest.sizes.min_size or 0.0))
            source += f", capped at {frac} x typical plate width {w:.0f}"
    return h, source


def face_sizes(model: Model, h: float, strip_aspect: float = 1.0, skewed_factor: float = 1.0,
               skewed_eta: float = 0.8, notched: float = 0.0) -> dict[int, float]:
    """gmsh face tag -> target size: web strips min(h, strip height), other faces
    scaled with the manifest's own per-face target."""
    man = model.manifest
    scale = h / float(man.sizes.target_size) if man.sizes.target_size else 1.0
    out = {}
    for tag, fi in model.tag_face.items():
        f = man.face(fi)
        if f.role == "web_strip":
            heights = [
                man.edge(model.tag_edge[c]).length
                for c in model.face_curves[tag]
                if "web_height" in man.edge(model.tag_edge[c]).roles
            ]
            strip = float(np.mean(heights)) if heights else f.target_size
            out[tag] = min(h, strip_aspect * strip)
            curves = model.face_curves[tag]
            if notched > 0 and any("opening" in man.edge(model.tag_edge[c]).roles for c in curves):
                # a strip notched by an opening: its ligaments are narrow
                per = sum(man.edge(model.tag_edge[c]).length for c in curves)
                if per > 0:
                    out[tag] = min(out[tag], notched * 2.0 * f.area / per)
        else:
            out[tag] = f.target_size * scale
            if f.eta is None or f.eta < skewed_eta:
                out[tag] *= skewed_factor
    return out


# ----------------------------------------------------------------------------- constraints
def _cycle(curves: list[int], ends: dict[int, tuple[int, ...]]):
    """Order a single closed loop of curves; returns [(curve, start_vertex, end_vertex)] or None."""
    if len(curves) < 3 or any(len(ends[c]) != 2 or ends[c][0] == ends[c][1] for c in curves):
        return None
    at = defaultdict(list)
    for c in curves:
        for v in ends[c]:
            at[v].append(c)
    if any(len(cs) != 2 for cs in at.values()):
        return None
    first = curves[0]
    v0, v = ends[first]
    out = [(first, v0, v)]
    used = {first}
    while v != v0:
        nxt = [c for c in at[v] if c not in used]
        if not nxt:
            return None
        c = nxt[0]
        a, b = ends[c]
        w = b if a == v else a
        out.append((c, v, w))
        used.add(c)
        v = w
    return out if len(out) == len(curves) else None


@dataclass
class Strip:
    """A face meshed as a transfinite (structured) quad patch."""

    face: int  # gmsh tag
    corners: list[int]
    long_sides: tuple[list[int], list[int]]
    height_sides: tuple[list[int], list[int]]


def _tangents(c: int, ends: tuple[int, ...]):
    """Unit tangents of curve c at its first and last vertex (pointing along the curve)."""
    import gmsh

    lo, hi = gmsh.model.getParametrizationBounds(1, c)
    d = np.asarray(gmsh.model.getDerivative(1, c, [lo[0], hi[0]]), dtype=float).reshape(2, 3)
    n = np.linalg.norm(d, axis=1)
    if np.any(n == 0):
        return None
    return d[0] / n[0], d[1] / n[1]


def face_layout(model: Model, tag: int, embedded: set, corner_angle: float = 30.0) -> Strip | None:
    """A single-loop face with exactly 4 corners (turning angle > corner_angle degrees),
    as 4 sides; for web strips the sides alternate height, long."""
    man = model.manifest
    if embedded:
        return None
    cyc = _cycle(model.face_curves[tag], model.curve_ends)
    if cyc is None:
        return None
    tang = []
    for c, a, b in cyc:
        t = _tangents(c, model.curve_ends[c])
        if t is None:
            return None
        t0, t1 = t
        if model.curve_ends[c][0] != a:  # walked backwards
            t0, t1 = -t1, -t0
        tang.append((t0, t1))
    n = len(cyc)
    cos_lim = math.cos(math.radians(corner_angle))
    # vertex between cyc[i-1] and cyc[i] is a corner when the direction turns enough
    is_corner = [float(np.dot(tang[i - 1][1], tang[i][0])) < cos_lim for i in range(n)]
    starts = [i for i in range(n) if is_corner[i]]
    if len(starts) != 4:
        return None
    sides = []
    for k in range(4):
        i, j = starts[k], starts[(k + 1) % 4]
        idx = list(range(i, j)) if j > i else list(range(i, n)) + list(range(0, j))
        sides.append([cyc[m][0] for m in idx])
    corners = [cyc[i][1] for i in starts]
    def height(side):
        return all("web_height" in man.edge(model.tag_edge[c]).roles for c in side)
    if height(sides[1]) and height(sides[3]) and not (height(sides[0]) and height(sides[2])):
        ls, hs = (sides[0], sides[2]), (sides[1], sides[3])
    else:
        hs, ls = (sides[0], sides[2]), (sides[1], sides[3])
    return Strip(tag, corners, ls, hs)


def apply_constraints(model: Model, h: float, options: MeshOptions, messages: list[str], stats: dict) -> None:
    import gmsh

    man = model.manifest
    extra = options.extra
    # embedded sub-shapes
    n_emb_e = n_emb_v = 0
    embedded_in: dict[int, set] = {}
    for f in man.faces:
        ft = model.face_tag[f.index]
        bnd = set(model.face_curves[ft])
        ce = [model.edge_tag[e] for e in f.embedded_edges if model.edge_tag[e] not in bnd]
        skipped = len(f.embedded_edges) - len(ce)
        if skipped:
            messages.append(f"face {f.index}: {skipped} embedded edge(s) are already on its boundary; not embedded again")
        if ce:
            gmsh.model.mesh.embed(1, ce, 2, ft)
            n_emb_e += len(ce)
        cv = [model.vertex_tag[v] for v in f.embedded_vertices]
        if cv:
            gmsh.model.mesh.embed(0, cv, 2, ft)
            n_emb_v += len(cv)
        if ce or cv:
            embedded_in[ft] = set(ce) | {("v", v) for v in cv}
    stats["embedded_edges"] = n_emb_e
    stats["embedded_vertices"] = n_emb_v

    fsize = face_sizes(model, h, float(extra.get("strip_aspect", STRIP_ASPECT)),
                       float(extra.get("skewed_size", SKEWED_SIZE)), float(extra.get("skewed_eta", SKEWED_ETA)),
                       float(extra.get("notched_size", NOTCHED_SIZE)))
    stats["face_size_min"] = float(min(fsize.values())) if fsize else None
    # point sizes: the smallest target of the faces around (edges on their own: h)
    vsize: dict[int, float] = {}
    for ft, curves in model.face_curves.items():
        for c in curves:
            for v in model.curve_ends[c]:
                vsize[v] = min(vsize.get(v, math.inf), fsize[ft])
    for ft, items in embedded_in.items():
        for it in items:
            if isinstance(it, tuple):
                vsize[it[1]] = min(vsize.get(it[1], math.inf), fsize[ft])
            else:
                for v in model.curve_ends[it]:
                    vsize[v] = min(vsize.get(v, math.inf), fsize[ft])

    # exact divisions
    count: dict[int, int] = {}
    fixed: set[int] = set()
    for e in man.edges:
        if e.divisions:
            c = model.edge_tag[e.index]
            count[c] = int(e.divisions)
            fixed.add(c)

    # structured faces: web strips (n x 1 quads) and, optionally, every other 4-cornered face
    mode = extra.get("transfinite", "all")  # "none" | "strips" | "all"
    angle = float(extra.get("corner_angle", 30.0))
    min_eta = float(extra.get("structured_min_eta", 0.0))
    patches: list[Strip] = []
    if mode != "none":
        for f in man.faces:
            if f.role != "web_strip" and mode != "all":
                continue
            ft = model.face_tag[f.index]
            s = face_layout(model, ft, embedded_in.get(ft, set()), angle)
            if s is None:
                continue
            if f.role != "web_strip" and f.eta is not None and f.eta < min_eta:
                continue
            patches.append(s)
    candidates = list(patches)
    length: dict[int, float] = {}
    for s in patches:
        for side in s.long_sides + s.height_sides:
            for c in side:
                length[c] = man.edge(model.tag_edge[c]).length
    natural: dict[int, float] = {}
    for c, L in length.items():
        csize = min(fsize[ft] for ft in model.curve_faces.get(c, [])) if model.curve_faces.get(c) else h
        natural[c] = L / csize
    # narrow structured faces (width below the element size): keep their elements
    # no longer than narrow_aspect x the width along the long sides
    narrow_aspect = float(extra.get("narrow_aspect", NARROW_ASPECT))
    if narrow_aspect > 0:
        for s in patches:
            if man.face(model.tag_face[s.face]).role == "web_strip":
                continue
            for this, other in ((s.long_sides, s.height_sides), (s.height_sides, s.long_sides)):
                width = 0.5 * sum(length[c] for side in other for c in side) 
                if width <= 0:
                    continue
                for side in this:
                    for c in side:
                        if c in fixed:
                            continue
                        csize = min(fsize[ft] for ft in model.curve_faces.get(c, [])) if model.curve_faces.get(c) else h
                        if width < csize:
                            natural[c] = max(natural[c], length[c] / (narrow_aspect * width))
    limit = float(extra.get("inflation_limit", 1.5))
    skew = float(extra.get("skew_limit", 20.0))
    aspect_lim = float(extra.get("aspect_limit", ASPECT_LIMIT))
    dropped: list[int] = []
    for _ in range(50):
        aspect_check = {id(s) for s in patches if man.face(model.tag_face[s.face]).role != "web_strip"}
        ok, culprits = _solve_counts(patches, count, fixed, natural, limit, length, skew, aspect_check, aspect_lim)
        if not culprits:
            break
        nonstrip = [s for s in culprits if man.face(model.tag_face[s.face]).role != "web_strip"]
        drop = nonstrip or culprits
        dropped.extend(model.tag_face[s.face] for s in drop)
        stats.setdefault("structured_dropped_why", {}).update({model.tag_face[s.face]: getattr(s, "why", "") for s in drop})
        ids = {id(s) for s in drop}
        patches = [s for s in patches if id(s) not in ids]
    stats["structured_dropped"] = sorted(dropped)
    structured = [s for s, good in zip(patches, ok) if good]
    # narrow 4-sided faces left unstructured: element size down to their width
    done_tags = {s.face for s in structured}
    n_narrow = 0
    narrow_size = bool(extra.get("narrow_size", False))
    for s in candidates:
        if s.face in done_tags or man.face(model.tag_face[s.face]).role == "web_strip":
            continue
        pair = [0.5 * sum(length[c] for side in sides for c in side) for sides in (s.long_sides, s.height_sides)]
        width = min(pair)
        if narrow_size and 0 < width < fsize[s.face]:
            n_narrow += 1
            for c in model.face_curves[s.face]:
                for v in model.curve_ends[c]:
                    vsize[v] = min(vsize.get(v, math.inf), max(width, 1e-3))
    stats["narrow_unstructured"] = n_narrow
    for _, v in gmsh.model.getEntities(0):
        gmsh.model.mesh.setSize([(0, v)], float(vsize.get(v, h)))
    for s in structured:
        for side in s.long_sides + s.height_sides:
            fixed.update(side)
    for c in sorted(fixed):
        gmsh.model.mesh.setTransfiniteCurve(c, count[c] + 1)
    for s in structured:
        gmsh.model.mesh.setTransfiniteSurface(s.face, "Left", s.corners)
        gmsh.model.mesh.setRecombine(2, s.face)
    strips = [f.index for f in man.faces if f.role == "web_strip"]
    done = {model.tag_face[s.face] for s in structured}
    # per-face 2D algorithm for the faces left unstructured
    algo_free = extra.get("algorithm_free")
    algo_web = extra.get("algorithm_web")
    for f in man.faces:
        ft = model.face_tag[f.index]
        if ft in done:
            continue
        a = algo_web if f.role == "web_strip" else algo_free
        if f.role != "web_strip" and (f.eta is None or f.eta < min_eta):
            a = extra.get("algorithm_skewed", a)
        if a is not None and int(a) != 9:  # PP per face needs the global cross field: leave it global
            gmsh.model.mesh.setAlgorithm(2, ft, int(a))
    stats["web_strips"] = len(strips)
    stats["web_strips_structured"] = sum(1 for i in strips if i in done)
    stats["faces_structured"] = len(done)
    failed = sorted(model.tag_face[s.face] for s, good in zip(patches, ok) if not good)
    if failed:
        messages.append(f"faces whose opposite sides could not be given equal node counts: {failed}")


def _solve_counts(patches: list[Strip], count: dict[int, int], fixed: set[int], natural: dict[int, float],
                 limit: float, length: dict[int, float] | None = None, skew_deg: float = 20.0,
                 aspect_check: set | None = None, aspect_limit: float = 0.0):
    """Node counts (segments per curve, written into `count`) such that opposite sides of
    every patch have the same number of segments.

    Opposite sides made of one curve each tie those curves into one class (same count);
    sides of several curves give sum constraints, met by raising the counts of the
    shorter side's classes. Returns (ok per patch, patches to drop because they
    inflate a class beyond `limit` x its natural count)."""
    parent: dict[int, int] = {}

    def find(c):
        parent.setdefault(c, c)
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    def pairs(s):
        return (s.long_sides, s.height_sides)

    for s in patches:
        for side in s.long_sides + s.height_sides:
            for c in side:
                find(c)
        for a, b in pairs(s):
            if len(a) == 1 and len(b) == 1:
                ra, rb = find(a[0]), find(b[0])
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    members: dict[int, list[int]] = defaultdict(list)
    for c in sorted(parent):
        members[find(c)].append(c)
    ccount: dict[int, int] = {}
    cnat: dict[int, float] = {}
    cfixed: set[int] = set()
    conflict: set[int] = set()
    for r, cs in members.items():
        fx = {count[c] for c in cs if c in fixed}
        if len(fx) > 1:
            conflict.add(r)
        if fx:
            ccount[r] = max(fx)
            cfixed.add(r)
        else:
            ccount[r] = max(1, int(round(max(natural.get(c, 1.0) for c in cs))))
        cnat[r] = max(1.0, max(natural.get(c, 1.0) for c in cs))
    multi = [(s, a, b) for s in patches for a, b in pairs(s) if not (len(a) == 1 and len(b) == 1)]
    for _ in range(200):
        changed = False
        for s, a, b in multi:
            na = sum(ccount[find(c)] for c in a)
            nb = sum(ccount[find(c)] for c in b)
            if na == nb:
                continue
            short = a if na < nb else b
            free = sorted({find(c) for c in short} - cfixed)
            if not free:
                continue
            for _ in range(abs(na - nb)):
                r = max(free, key=lambda r: (cnat[r] / ccount[r], -r))
                ccount[r] += 1
            changed = True
        if not changed:
            break
    inflated = {r for r in ccount if r not in cfixed and ccount[r] > limit * cnat[r] + 1}
    culprits = [s for s, a, b in multi if any(find(c) in inflated for c in a + b)]
    seen = set()
    culprits = [s for s in culprits if not (id(s) in seen or seen.add(id(s)))]
    for s in culprits:
        s.why = "inflation"
    for c in parent:
        count[c] = ccount[find(c)]
    ok = []
    tan_lim = math.tan(math.radians(skew_deg))
    for s in patches:
        good = all(sum(count[c] for c in a) == sum(count[c] for c in b) for a, b in pairs(s))
        good = good and not any(find(c) in conflict for side in s.long_sides + s.height_sides for c in side)
        ok.append(good)
        if good and length is not None and id(s) not in seen:
            for (a, b), (p, q) in ((s.long_sides, s.height_sides), (s.height_sides, s.long_sides)):
                width = 0.5 * (sum(length[c] for c in p) + sum(length[c] for c in q))
                dev = _side_offset(a, b, count, length)
                if dev > tan_lim * width + 1e-9:
                    s.why = f"skew {dev:.0f}/{width:.0f}"
                    culprits.append(s)
                    seen.add(id(s))
                    break
        if good and length is not None and id(s) not in seen and aspect_limit > 0 and aspect_check and id(s) in aspect_check:
            if _corner_aspect(s, count, length) > aspect_limit:
                s.why = "aspect"
                culprits.append(s)
                seen.add(id(s))
    return ok, culprits


def _corner_aspect(s: Strip, count: dict[int, int], length: dict[int, float]) -> float:
    """Largest aspect ratio of the corner elements of a structured patch (element edge
    along each side taken as the side's first / last curve length over its count)."""
    worst = 1.0
    for a in (s.long_sides[0], s.long_sides[1]):
        for b in (s.height_sides[0], s.height_sides[1]):
            for ca in (a[0], a[-1]):
                for cb in (b[0], b[-1]):
                    ea = length[ca] / max(count[ca], 1)
                    eb = length[cb] / max(count[cb], 1)
                    if min(ea, eb) > 0:
                        worst = max(worst, max(ea, eb) / min(ea, eb))
    return worst


def _side_offset(a: list[int], b: list[int], count: dict[int, int], length: dict[int, float]) -> float:
    """Largest offset (length units) between the i-th nodes of two opposite sides when
    both are laid along their mean length (b runs the other way round the loop)."""
    def positions(side):
        pos = [0.0]
        for c in side:
            step = length[c] / count[c]
            base = pos[-1]
            pos.extend([base + step * (k + 1) for k in range(count[c])])
        arr = np.array(pos)
        return arr / arr[-1] if arr[-1] > 0 else arr
    fa = positions(a)
    fb = positions(b)[::-1]
    fb = 1.0 - fb
    if len(fa) != len(fb):
        return math.inf
    mean = 0.5 * (sum(length[c] for c in a) + sum(length[c] for c in b))
    return float(np.max(np.abs(fa - fb))) * mean


# ----------------------------------------------------------------------------- generation
STRIP_ASPECT = 2.5
"""Web strip elements are up to this many strip heights long (aspect ratio <= 3 is the rule)."""

SKEWED_SIZE = 1.0
"""Element size factor on faces whose outline is not a good quad (eta < SKEWED_ETA, or
not four-cornered): finer elements there let the interior recover from the corners."""
SKEWED_ETA = 0.8

NOTCHED_SIZE = 0.0
"""Web strips cut by an opening: element size at most this x 2 area / perimeter (0: off)."""

NARROW_ASPECT = 2.5
"""Structured faces narrower than the element size: elements up to this many widths long."""

ASPECT_LIMIT = 3.0
"""Structured (non-web) faces whose corner elements would be longer than this many
times their width are left to the unstructured algorithm."""

DEFAULTS_PP = {
    "algorithm_1d": 6,
    "algorithm_free": 8,  # faces left unstructured: Frontal-Delaunay for quads (recombined)
    "structured_min_eta": 0.8,  # structure non-web faces only when their outline is a good quad
    "Mesh.Algorithm": 9,
    "Mesh.RecombineAll": 1,
    "Mesh.RecombinationAlgorithm": 0,
    "Mesh.MeshSizeFromCurvature": 0,
    "Mesh.MeshSizeExtendFromBoundary": 1,
    "Mesh.MeshSizeFromPoints": 1,
    "Mesh.Smoothing": 1,
    "Mesh.Optimize": 0,
    "Mesh.RecombineOptimizeTopology": 5,
}


def set_options(opts: dict) -> None:
    import gmsh

    for k, v in opts.items():
        if isinstance(v, str):
            gmsh.option.setString(k, v)
        else:
            gmsh.option.setNumber(k, float(v))


def generate(opts: dict, h: float, messages: list[str], stats: dict, progress=None) -> None:
    import gmsh

    opts = dict(opts)
    opts.setdefault("Mesh.MeshSizeMax", h)
    set_options({k: v for k, v in opts.items() if "." in k})
    t0 = time.perf_counter()
    algo_1d = opts.pop("algorithm_1d", None)
    if algo_1d is not None:
        gmsh.option.setNumber("Mesh.Algorithm", algo_1d)
    gmsh.model.mesh.generate(1)
    if algo_1d is not None:
        gmsh.option.setNumber("Mesh.Algorithm", opts["Mesh.Algorithm"])
    stats["time_1d"] = time.perf_counter() - t0
    if progress:
        progress("mesh 2D", 0.4)
    t0 = time.perf_counter()
    try:
        gmsh.model.mesh.generate(2)
    except Exception as exc:
        err = _one_line(exc)
        rec = opts.get("Mesh.RecombinationAlgorithm", 0)
        if rec not in (0, 1):
            messages.append(f"full-quad recombination (RecombinationAlgorithm {rec}) failed: {err}; fell back to simple recombination")
        else:
            messages.append(f"2D meshing with {opts.get('Mesh.Algorithm')} failed: {err}; fell back to Packing of Parallelograms")
            gmsh.option.setNumber("Mesh.Algorithm", 9)
        gmsh.option.setNumber("Mesh.RecombinationAlgorithm", 0)
        try:
            gmsh.model.mesh.clear()
            if algo_1d is not None:
                gmsh.option.setNumber("Mesh.Algorithm", algo_1d)
            gmsh.model.mesh.generate(1)
            gmsh.option.setNumber("Mesh.Algorithm", 9 if rec in (0, 1) else opts["Mesh.Algorithm"])
            gmsh.model.mesh.generate(2)
        except Exception as exc2:
            raise MeshingError(f"2D meshing failed: {_one_line(exc2)}") from None
    for method in opts.get("optimize") or ():
        gmsh.model.mesh.optimize(str(method), niter=int(opts.get("optimize_iter", 1)))
    stats["time_2d"] = time.perf_counter() - t0


# ----------------------------------------------------------------------------- extraction
def _plate_source(face) -> int | None:
    for s in face.sources:
        if s.kind == "plate":
            return s.id
    return face.sources[0].id if face.sources else None


def extract(model: Model, stats: dict, messages: list[str]) -> ShellMesh:
    import gmsh

    man = model.manifest
    ntags, coords, _ = gmsh.model.mesh.getNodes()
    ntags = np.asarray(ntags, dtype=np.int64)
    coords = np.asarray(coords, dtype=float).reshape(-1, 3)
    # elements per face, in manifest face order
    quads, trias, qface, tface = [], [], [], []
    sicn = []
    for f in man.faces:
        ft = model.face_tag[f.index]
        types, etags, enodes = gmsh.model.mesh.getElements(2, ft)
        for typ, et, en in zip(types, etags, enodes):
            en = np.asarray(en, dtype=np.int64)
            if typ == 3:
                quads.append(en.reshape(-1, 4))
                qface.append(np.full(len(et), f.index, dtype=np.int64))
            elif typ == 2:
                trias.append(en.reshape(-1, 3))
                tface.append(np.full(len(et), f.index, dtype=np.int64))
            else:
                raise MeshingError(f"face {f.index}: unexpected gmsh element type {typ}")
            if len(et):
                sicn.append(np.asarray(gmsh.model.mesh.getElementQualities(list(et), "minSICN")))
    beams, bedge = [], []
    rod_edges = sorted(e.index for e in man.edges if e.rod is not None)
    for ei in rod_edges:
        ct = model.edge_tag[ei]
        types, etags, enodes = gmsh.model.mesh.getElements(1, ct)
        for typ, et, en in zip(types, etags, enodes):
            if typ == 1:
                beams.append(np.asarray(en, dtype=np.int64).reshape(-1, 2))
                bedge.append(np.full(len(et), ei, dtype=np.int64))
    lines: dict[int, list[np.ndarray]] = defaultdict(list)
    for e in man.edges:
        if "imprint_line" not in e.roles:
            continue
        ids = [s.id for s in e.sources if s.kind == "line"]
        if not ids:
            continue
        _, _, enodes = gmsh.model.mesh.getElements(1, model.edge_tag[e.index])
        pairs = np.asarray(enodes[0], dtype=np.int64).reshape(-1, 2) if len(enodes) else np.zeros((0, 2), np.int64)
        for lid in ids:
            lines[lid].append(pairs)
    points: dict[int, int] = {}
    for v in man.vertices:
        ids = [s.id for s in v.sources if s.kind == "response_point"]
        if not ids:
            continue
        tags, _, _ = gmsh.model.mesh.getNodes(0, model.vertex_tag[v.index])
        if len(tags) != 1:
            raise MeshingError(f"vertex {v.index} (response point {ids[0]}) has no mesh node")
        for pid in ids:
            points[pid] = int(tags[0])

    cat = lambda parts, k: np.concatenate(parts) if parts else np.zeros((0, k), dtype=np.int64)  # noqa: E731
    q, t, b = cat(quads, 4), cat(trias, 3), cat(beams, 2)
    qf, tf, be = cat(qface, 1).ravel(), cat(tface, 1).ravel(), cat(bedge, 1).ravel()

    # compact numbering in gmsh node-tag order, used nodes only
    used = np.unique(np.concatenate([q.ravel(), t.ravel(), b.ravel(), np.array(list(points.values()), dtype=np.int64)]))
    order = np.argsort(ntags)
    pos = np.searchsorted(ntags[order], used)
    nodes = coords[order[pos]]
    remap = lambda a: np.searchsorted(used, a).astype(np.int64)  # noqa: E731
    q, t, b = remap(q), remap(t), remap(b)
    points = {pid: int(np.searchsorted(used, tag)) for pid, tag in sorted(points.items())}
    line_edges = {lid: remap(np.concatenate(parts)) for lid, parts in sorted(lines.items())}

    _orient(model, nodes, q, qf, t, tf)

    groups: list[Group] = []
    gindex: dict[tuple, int] = {}

    def group(kind, gid, thickness=None):
        key = (kind, gid)
        if key not in gindex:
            gindex[key] = len(groups)
            groups.append(Group(kind, gid, thickness))
        return gindex[key]

    face_group = {}
    for f in sorted(man.faces, key=lambda f: (_plate_source(f) or 0, f.index)):
        face_group[f.index] = group("plate", _plate_source(f), f.thickness)
    edge_group = {ei: group("rod", man.edge(ei).rod) for ei in sorted(rod_edges, key=lambda i: (man.edge(i).rod, i))}
    qg = np.array([face_group[i] for i in qf], dtype=np.int64)
    tg = np.array([face_group[i] for i in tf], dtype=np.int64)
    bg = np.array([edge_group[i] for i in be], dtype=np.int64)

    if sicn:
        s = np.concatenate(sicn)
        stats["sicn_min"] = float(s.min())
        stats["sicn_mean"] = float(s.mean())
        stats["sicn_below_0.3"] = int(np.count_nonzero(s < 0.3))
    stats.update(n_nodes=len(nodes), n_quads=len(q), n_trias=len(t), n_beams=len(b))
    return ShellMesh(
        nodes=nodes,
        quads=q,
        trias=t,
        beams=b,
        groups=groups,
        quad_group=qg,
        tria_group=tg,
        beam_group=bg,
        point_nodes=points,
        quad_face=qf,
        tria_face=tf,
        beam_edge=be,
        line_edges=line_edges,
    )


def _orient(model: Model, nodes, q, qf, t, tf) -> None:
    """Flip elements so that each is counter-clockwise about its BREP face's normal."""
    import gmsh

    for conn, fidx in ((q, qf), (t, tf)):
        if not len(conn):
            continue
        p = nodes[conn]
        cen = p.mean(axis=1)
        if conn.shape[1] == 4:
            n_el = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
        else:
            n_el = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        ref = np.empty_like(n_el)
        for fi in np.unique(fidx):
            sel = np.nonzero(fidx == fi)[0]
            ft = model.face_tag[int(fi)]
            uv = gmsh.model.getParametrization(2, ft, cen[sel].ravel().tolist())
            ref[sel] = np.asarray(gmsh.model.getNormal(ft, uv), dtype=float).reshape(-1, 3)
        flip = np.einsum("ij,ij->i", n_el, ref) < 0
        if np.any(flip):
            conn[flip] = conn[flip][:, ::-1]


# ----------------------------------------------------------------------------- the run
def run(brep_path, manifest: Manifest, options: MeshOptions | None, defaults: dict, backend: str) -> MeshResult:
    options = options or MeshOptions()
    # the backend's own knob defaults (names without a dot) under the caller's extras
    knobs = {k: v for k, v in defaults.items() if "." not in k and k != "algorithm_1d"}
    if knobs:
        options = replace(options, extra={**knobs, **options.extra})
    progress = options.progress
    messages: list[str] = []
    stats: dict = {"backend": backend}
    t_all = time.perf_counter()
    with Session(options.threads) as session:
        if progress:
            progress("import", 0.0)
        t0 = time.perf_counter()
        import_brep(brep_path)
        model = match_entities(manifest, messages)
        stats["time_import"] = time.perf_counter() - t0
        h, source = size_rule(manifest, options, model)
        stats["size"] = h
        stats["size_source"] = source
        if progress:
            progress("constraints", 0.1)
        t0 = time.perf_counter()
        apply_constraints(model, h, options, messages, stats)
        stats["time_constraints"] = time.perf_counter() - t0
        opts = dict(defaults)
        opts.update({k: v for k, v in options.extra.items() if "." in k or k in ("algorithm_1d", "optimize", "optimize_iter")})
        stats["gmsh_options"] = dict(sorted(opts.items()))
        if progress:
            progress("mesh 1D", 0.2)
        generate(opts, h, messages, stats, progress)
        if progress:
            progress("extract", 0.9)
        t0 = time.perf_counter()
        mesh = extract(model, stats, messages)
        stats["time_extract"] = time.perf_counter() - t0
        errors = [m for m in session.log() if m.startswith("Error")]
        messages.extend(_one_line(m) for m in errors[:5])
    stats["time_total"] = time.perf_counter() - t_all
    if progress:
        progress("done", 1.0)
    return MeshResult(mesh=mesh, stats=stats, messages=messages, backend=backend)
