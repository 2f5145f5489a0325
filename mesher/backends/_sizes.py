"""Element sizes: the global target (`size_rule`) and the per-face targets (`face_sizes`)."""
from __future__ import annotations

import numpy as np

from ..manifest import Manifest
from . import MeshOptions
from ._match import Model

SIZE_FACTOR = 1.15
"""Global size = manifest target x this (the manifest's target is the legacy
DistancesForMeshSize max; structured faces and strips keep elements near it) ..."""

WIDTH_FRACTION = 0.3
"""... but at most this fraction of the typical plate width (the area-weighted 25th
percentile of 2 x area / perimeter over the non-web faces): models made of small or
narrow plates need several elements across them for the interior to recover from
skewed corners."""

STRIP_ASPECT = 2.5
"""Web strip elements are up to this many strip heights long (aspect ratio <= 3 is the rule)."""

SKEWED_SIZE = 1.0
"""Element size factor on faces whose outline is not a good quad (eta < SKEWED_ETA, or
not four-cornered): finer elements there let the interior recover from the corners."""
SKEWED_ETA = 0.8

NOTCHED_SIZE = 0.0
"""Web strips cut by an opening: element size at most this x 2 area / perimeter (0: off)."""


def typical_width(model: Model, quantile: float = 0.25) -> float | None:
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


def size_rule(manifest: Manifest, options: MeshOptions, model: Model | None = None) -> tuple[float, str]:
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


def face_sizes(model: Model, h: float, strip_aspect: float, skewed_factor: float,
               skewed_eta: float, notched: float) -> dict[int, float]:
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
