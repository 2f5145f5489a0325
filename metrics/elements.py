"""Per-element quality of a shell mesh, one value per element, quads first then trias.

    q = element_quality(nodes, quads, trias)
    q["eta"][i], q["aspect_ratio"][i], q["min_angle_deg"][i], q["violations"][i] ...

The measures are those `quality.summarize` counts (the same `element_metrics`), so a
viewer colouring by them shows what the summary averages:

- ``eta``: the seed paper's quad quality, ``max(1 - (2/pi) max_i |pi/2 - a_i|, 0)``,
  0 for a folded quad; NaN for triangles (the paper defines it for quads only).
- ``aspect_ratio``: longest edge / shortest edge (inf for a zero-length edge).
- ``min_angle_deg``, ``max_angle_deg``: the smallest and largest interior angle.
- ``angle_deviation_deg``: how far the worst angle is from the ideal one (90 for
  quads, 60 for triangles).
- ``warp_deg``: the quad's warping (`quality.warping`); 0 for triangles.
- ``violations``: a bit field, one bit per rule the element breaks (`RULE_BITS`).
"""
from __future__ import annotations

import numpy as np

from .quality import (
    IRREGULAR_ANGLE_DEG,
    RULE_QUAD_ANGLE_DEG,
    RULE_QUAD_ASPECT,
    RULE_TRIA_ASPECT,
    RULE_WARP_DEG,
    _ANG_EPS,
    _REL_EPS,
    as_conn,
    as_nodes,
    element_metrics,
)

HARD_MIN_ANGLE_DEG = IRREGULAR_ANGLE_DEG[0]
"""No shell element may have an angle below this (the hard constraint on worst elements)."""
HARD_MAX_ASPECT = 10.0
"""No shell element may have an aspect ratio above this."""

RULE_BITS = (
    (1, "quad_angle", f"quad angle outside {RULE_QUAD_ANGLE_DEG[0]:g}-{RULE_QUAD_ANGLE_DEG[1]:g} deg "
                      "(a folded quad too)"),
    (2, "quad_aspect", f"quad aspect ratio above {RULE_QUAD_ASPECT:g}"),
    (4, "tria_aspect", f"triangle aspect ratio above {RULE_TRIA_ASPECT:g}"),
    (8, "quad_warp", f"quad warping above {RULE_WARP_DEG:g} deg"),
    (16, "folded", "folded (non-convex or degenerate) quad"),
    (32, "angle_below_10", f"an angle below {HARD_MIN_ANGLE_DEG:g} deg (any shell element)"),
    (64, "aspect_above_10", f"aspect ratio above {HARD_MAX_ASPECT:g} (any shell element)"),
    (128, "tria_on_web", "a triangle on a web strip"),
)
"""(bit value, key, what it means). Bits 1, 2, 4 and 8 are the class rules the summary
counts in `n_rule_violations`; 16 is the paper's folded quad; 32 and 64 the hard limits
on worst elements; 128 the rule of no triangles on webs, set only where the caller says
which triangles are on webs (`tria_on_web`: the mesh alone does not know its webs)."""

BIT = {key: value for value, key, _ in RULE_BITS}


def element_quality(nodes, quads, trias, tria_on_web=None, em: dict | None = None) -> dict[str, np.ndarray]:
    """Per shell element (quads 0..Q-1, then trias Q..Q+T-1): the measures listed in the
    module's docstring as float64 arrays, and ``violations`` as uint8. `tria_on_web`: an
    optional (T,) bool mask of the triangles on webs (sets bit 128). `em`:
    `quality.element_metrics` of the same elements, when already computed."""
    t = as_conn(trias, 3, "trias")
    if em is None:
        em = element_metrics(as_nodes(nodes), as_conn(quads, 4, "quads"), t)
    qa, ta = em["quad_angles_deg"], em["tria_angles_deg"]

    def per_row(a, fn):
        return fn(a, axis=1) if len(a) else np.zeros(0)

    min_angle = np.concatenate([per_row(qa, np.min), per_row(ta, np.min)])
    max_angle = np.concatenate([per_row(qa, np.max), per_row(ta, np.max)])
    deviation = np.concatenate([per_row(np.abs(qa - 90.0), np.max), per_row(np.abs(ta - 60.0), np.max)])
    aspect = np.concatenate([em["quad_aspect"], em["tria_aspect"]])

    bits_q = (em["quad_rule_angle"] * BIT["quad_angle"] | em["quad_rule_aspect"] * BIT["quad_aspect"]
              | em["quad_rule_warp"] * BIT["quad_warp"] | em["quad_folded"] * BIT["folded"]).astype(np.uint8)
    bits_t = (em["tria_rule_aspect"] * BIT["tria_aspect"]).astype(np.uint8)
    if tria_on_web is not None:
        bits_t |= (np.asarray(tria_on_web, dtype=bool) * BIT["tria_on_web"]).astype(np.uint8)
    bits = np.concatenate([bits_q, bits_t])
    bits |= ((min_angle < HARD_MIN_ANGLE_DEG - _ANG_EPS) * BIT["angle_below_10"]).astype(np.uint8)
    bits |= ((aspect > HARD_MAX_ASPECT * (1 + _REL_EPS)) * BIT["aspect_above_10"]).astype(np.uint8)

    return {
        "eta": np.concatenate([em["quad_eta"], np.full(len(t), np.nan)]),
        "aspect_ratio": aspect,
        "min_angle_deg": min_angle,
        "max_angle_deg": max_angle,
        "angle_deviation_deg": deviation,
        "warp_deg": np.concatenate([em["quad_warp_deg"], np.zeros(len(t))]),
        "violations": bits,
    }


def rules_broken(bits: int) -> list[str]:
    """The keys of the rules a violation bit field names, in bit order."""
    return [key for value, key, _ in RULE_BITS if int(bits) & value]


__all__ = ["BIT", "HARD_MAX_ASPECT", "HARD_MIN_ANGLE_DEG", "RULE_BITS", "element_quality", "rules_broken"]
