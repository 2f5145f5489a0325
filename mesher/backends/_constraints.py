"""Everything set on the gmsh model before meshing (`apply_constraints`): embedded
edges / vertices, point sizes, exact divisions, structured faces (web strips as
transfinite n x 1 quad strips, the long sides with equal node counts) and the
per-face 2D algorithm of the faces left unstructured."""
from __future__ import annotations

import math

from . import MeshOptions
from ._match import Model
from ._sizes import NOTCHED_SIZE, SKEWED_ETA, SKEWED_SIZE, STRIP_ASPECT, face_sizes
from ._structured import ASPECT_LIMIT, NARROW_ASPECT, Strip, face_layout, solve_counts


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
        ok, culprits = solve_counts(patches, count, fixed, natural, limit, length, skew, aspect_check, aspect_lim)
        if not culprits:
            break
        nonstrip = [s for s in culprits if man.face(model.tag_face[s.face]).role != "web_strip"]
        drop = nonstrip or culprits
        dropped.extend(model.tag_face[s.face] for s in drop)
        stats.setdefault("structured_dropped_why", {}).update({model.tag_face[s.face]: s.why for s in drop})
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
