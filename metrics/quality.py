"""Per-element shape quality of shell meshes and the mesh-level quality summary.

All functions are vectorised over elements and work on 3D (possibly warped)
shell elements; 2D node arrays are padded with z = 0.

Definitions (seed paper), for a quad q with interior angles a_i::

    eta(q) = max(1 - (2/pi) * max_i |pi/2 - a_i|, 0),  and 0 if q is folded

and, over a mesh T made of quads T_q and triangles T_t (beams not counted):

* ``eta_bar = 100 * mean(eta over T_q)``
* ``xi = 100 * #(quads with all four angles in [80, 100] deg) / |T|``
* ``tau = 100 * (1 - |T_t| / |T|)``
* ``delta = 100 * #(irregular elements) / |T|`` where a quad is irregular if
  its aspect ratio is > 3, an angle is < 10 or > 170 deg, or it is folded,
  and a triangle is irregular if its aspect ratio is >= 5 or an angle is
  < 10 or > 170 deg.  Aspect ratio = longest edge / shortest edge.

Class-rule checks: quad angles within [45, 135] deg, quad aspect <= 3,
triangle aspect <= 5, quad warping <= 10 deg.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "quad_angles",
    "tria_angles",
    "is_folded",
    "quad_eta",
    "aspect_ratio",
    "warping",
    "element_metrics",
    "summarize",
    "quality_summary",
    "worst_elements",
]

# Thresholds (degrees / ratios).
XI_RANGE_DEG = (80.0, 100.0)
IRREGULAR_ANGLE_DEG = (10.0, 170.0)
IRREGULAR_QUAD_ASPECT = 3.0  # irregular if >
IRREGULAR_TRIA_ASPECT = 5.0  # irregular if >=
RULE_QUAD_ANGLE_DEG = (45.0, 135.0)
RULE_QUAD_ASPECT = 3.0  # violation if >
RULE_TRIA_ASPECT = 5.0  # violation if >
RULE_WARP_DEG = 10.0  # violation if >

# Tolerance on threshold comparisons, so that e.g. an exact 45 deg rhombus or
# an exact 3:1 rectangle is judged by its nominal value, not by round-off.
_ANG_EPS = 1e-9  # degrees
_REL_EPS = 1e-12  # relative, for aspect ratios


# --------------------------------------------------------------------------
# input normalisation
# --------------------------------------------------------------------------
def as_nodes(nodes) -> np.ndarray:
    """Return nodes as a float (N, 3) array (2D coordinates get z = 0)."""
    pts = np.asarray(nodes, dtype=float)
    if pts.size == 0:
        return np.zeros((0, 3))
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"nodes must have shape (N, 2) or (N, 3), got {pts.shape}")
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    return pts


def as_conn(elems, k: int, name: str = "elements") -> np.ndarray:
    """Return connectivity as an int64 (M, k) array; None / empty -> (0, k)."""
    if elems is None:
        return np.zeros((0, k), dtype=np.int64)
    arr = np.asarray(elems)
    if arr.size == 0:
        return np.zeros((0, k), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != k:
        raise ValueError(f"{name} must have shape (M, {k}), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must be integer node indices, got dtype {arr.dtype}")
    return arr.astype(np.int64, copy=False)


# --------------------------------------------------------------------------
# per-element functions
# --------------------------------------------------------------------------
def _polygon_angles(nodes, elems, k: int, name: str) -> np.ndarray:
    pts = as_nodes(nodes)
    conn = as_conn(elems, k, name)
    p = pts[conn]  # (M, k, 3)
    prev = np.roll(p, 1, axis=1) - p
    nxt = np.roll(p, -1, axis=1) - p
    cross = np.linalg.norm(np.cross(prev, nxt), axis=2)
    dot = np.einsum("mki,mki->mk", prev, nxt)
    # arctan2 is accurate near 0 and pi; a zero-length edge gives angle 0.
    return np.arctan2(cross, dot)


def quad_angles(nodes, quads) -> np.ndarray:
    """Interior corner angles (Q, 4) in radians, computed in 3D from the two
    edge vectors at each corner (angles lie in [0, pi]; for folded quads the
    value is not the true reflex angle, see :func:`is_folded`)."""
    return _polygon_angles(nodes, quads, 4, "quads")


def tria_angles(nodes, trias) -> np.ndarray:
    """Interior corner angles (T, 3) of triangles in radians."""
    return _polygon_angles(nodes, trias, 3, "trias")


def is_folded(nodes, quads) -> np.ndarray:
    """(Q,) bool: quad is folded / non-convex / self-intersecting / degenerate.

    The reference normal is the quad's vector area, (d1 x d2) with the two
    diagonals; a quad is convex iff the corner cross product
    (P_i - P_{i-1}) x (P_{i+1} - P_i) points along that normal at all four
    corners.  A zero corner (collinear edges, collapsed node) counts as folded.
    """
    pts = as_nodes(nodes)
    conn = as_conn(quads, 4, "quads")
    p = pts[conn]
    normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])  # (Q, 3)
    e_in = p - np.roll(p, 1, axis=1)  # edge arriving at corner i
    e_out = np.roll(p, -1, axis=1) - p  # edge leaving corner i
    corner = np.cross(e_in, e_out)  # (Q, 4, 3)
    s = np.einsum("qki,qi->qk", corner, normal)
    return np.any(s <= 0.0, axis=1)


def quad_eta(nodes, quads, angles=None, folded=None) -> np.ndarray:
    """(Q,) shape quality eta in [0, 1]; 1 for a rectangle, 0 when folded.

    ``angles`` / ``folded`` may be passed when already computed."""
    if angles is None:
        angles = quad_angles(nodes, quads)
    if folded is None:
        folded = is_folded(nodes, quads)
    if len(angles) == 0:
        return np.zeros(0)
    dev = np.max(np.abs(np.pi / 2 - angles), axis=1)
    eta = np.maximum(1.0 - (2.0 / np.pi) * dev, 0.0)
    eta[np.asarray(folded, dtype=bool)] = 0.0
    return eta


def aspect_ratio(nodes, elems) -> np.ndarray:
    """(M,) longest edge / shortest edge of polygonal elements (M, k), k >= 3.

    A zero-length edge gives ``inf``."""
    pts = as_nodes(nodes)
    arr = np.asarray(elems) if elems is not None else np.zeros((0, 3), dtype=np.int64)
    if arr.size == 0:
        return np.zeros(0)
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise ValueError(f"elements must have shape (M, k>=3), got {arr.shape}")
    conn = as_conn(arr, arr.shape[1])
    p = pts[conn]
    lengths = np.linalg.norm(np.roll(p, -1, axis=1) - p, axis=2)
    lmax = lengths.max(axis=1)
    lmin = lengths.min(axis=1)
    out = np.full(len(conn), np.inf)
    ok = lmin > 0
    out[ok] = lmax[ok] / lmin[ok]
    return out


def warping(nodes, quads) -> np.ndarray:
    """(Q,) warping angle in degrees: for each diagonal split, the angle
    between the normals of the two triangles; the max over both splits.
    0 for a planar (non-folded) quad."""
    pts = as_nodes(nodes)
    conn = as_conn(quads, 4, "quads")
    if len(conn) == 0:
        return np.zeros(0)
    p = pts[conn]
    p0, p1, p2, p3 = p[:, 0], p[:, 1], p[:, 2], p[:, 3]

    def between(n1, n2):
        c = np.linalg.norm(np.cross(n1, n2), axis=1)
        d = np.einsum("qi,qi->q", n1, n2)
        return np.degrees(np.arctan2(c, d))

    # split along 0-2: triangles (0,1,2) and (0,2,3)
    a = between(np.cross(p1 - p0, p2 - p0), np.cross(p2 - p0, p3 - p0))
    # split along 1-3: triangles (1,2,3) and (1,3,0)
    b = between(np.cross(p2 - p1, p3 - p1), np.cross(p3 - p1, p0 - p1))
    return np.maximum(a, b)


# --------------------------------------------------------------------------
# mesh-level summary
# --------------------------------------------------------------------------
CHUNK = 16384
"""Elements measured at a time: the temporaries of a chunk stay in the processor's
cache, so the time grows linearly with the mesh (on the 30 x 30 grid, whole arrays
took 1.7x the CPU time per element that the 15 x 15 grid took)."""


def element_metrics(nodes, quads, trias) -> dict:
    """All per-element quantities used by :func:`summarize`, as arrays.

    Keys: quad_angles_deg (Q,4), quad_eta, quad_folded, quad_aspect,
    quad_warp_deg, quad_xi, quad_irregular, quad_rule_angle, quad_rule_aspect,
    quad_rule_warp, tria_angles_deg (T,3), tria_aspect, tria_irregular,
    tria_rule_aspect. Measured CHUNK elements at a time (each element alone).
    """
    pts = as_nodes(nodes)
    q = as_conn(quads, 4, "quads")
    t = as_conn(trias, 3, "trias")
    n_chunks = max(-(-len(q) // CHUNK), -(-len(t) // CHUNK), 1)
    if n_chunks == 1:
        return _element_metrics(pts, q, t)
    parts = [_element_metrics(pts, q[i * CHUNK:(i + 1) * CHUNK], t[i * CHUNK:(i + 1) * CHUNK])
             for i in range(n_chunks)]
    return {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}


def _element_metrics(pts: np.ndarray, q: np.ndarray, t: np.ndarray) -> dict:
    qa = quad_angles(pts, q)
    folded = is_folded(pts, q)
    eta = quad_eta(pts, q, angles=qa, folded=folded)
    qa_deg = np.degrees(qa)
    q_ar = aspect_ratio(pts, q)
    warp = warping(pts, q)

    ta_deg = np.degrees(tria_angles(pts, t))
    t_ar = aspect_ratio(pts, t)

    lo_i, hi_i = IRREGULAR_ANGLE_DEG
    q_bad_angle = np.any((qa_deg < lo_i - _ANG_EPS) | (qa_deg > hi_i + _ANG_EPS), axis=1)
    t_bad_angle = np.any((ta_deg < lo_i - _ANG_EPS) | (ta_deg > hi_i + _ANG_EPS), axis=1)

    lo_x, hi_x = XI_RANGE_DEG
    q_xi = np.all((qa_deg >= lo_x - _ANG_EPS) & (qa_deg <= hi_x + _ANG_EPS), axis=1) & ~folded

    lo_r, hi_r = RULE_QUAD_ANGLE_DEG
    q_rule_angle = (
        np.any((qa_deg < lo_r - _ANG_EPS) | (qa_deg > hi_r + _ANG_EPS), axis=1) | folded
    )

    return {
        "quad_angles_deg": qa_deg,
        "quad_eta": eta,
        "quad_folded": folded,
        "quad_aspect": q_ar,
        "quad_warp_deg": warp,
        "quad_xi": q_xi,
        "quad_irregular": (q_ar > IRREGULAR_QUAD_ASPECT * (1 + _REL_EPS)) | q_bad_angle | folded,
        "quad_rule_angle": q_rule_angle,
        "quad_rule_aspect": q_ar > RULE_QUAD_ASPECT * (1 + _REL_EPS),
        "quad_rule_warp": warp > RULE_WARP_DEG + _ANG_EPS,
        "tria_angles_deg": ta_deg,
        "tria_aspect": t_ar,
        "tria_irregular": (t_ar >= IRREGULAR_TRIA_ASPECT * (1 - _REL_EPS)) | t_bad_angle,
        "tria_rule_aspect": t_ar > RULE_TRIA_ASPECT * (1 + _REL_EPS),
    }


def _pct(num: int, den: int):
    return 100.0 * num / den if den else None


def _fmax(a):
    return float(np.max(a)) if len(a) else None


def _fmin(a):
    return float(np.min(a)) if len(a) else None


def summarize(em: dict, quad_mask=None, tria_mask=None) -> dict:
    """Summary dict (see :func:`quality_summary`) of the per-element metrics
    ``em`` from :func:`element_metrics`, optionally restricted to the
    elements selected by boolean/index masks."""
    if quad_mask is not None or tria_mask is not None:
        qm = slice(None) if quad_mask is None else quad_mask
        tm = slice(None) if tria_mask is None else tria_mask
        em = {k: (v[qm] if k.startswith("quad_") else v[tm]) for k, v in em.items()}

    nq = int(len(em["quad_eta"]))
    nt = int(len(em["tria_aspect"]))
    n = nq + nt

    n_xi = int(np.count_nonzero(em["quad_xi"]))
    n_irr_q = int(np.count_nonzero(em["quad_irregular"]))
    n_irr_t = int(np.count_nonzero(em["tria_irregular"]))
    n_rule_angle = int(np.count_nonzero(em["quad_rule_angle"]))
    n_rule_qar = int(np.count_nonzero(em["quad_rule_aspect"]))
    n_rule_tar = int(np.count_nonzero(em["tria_rule_aspect"]))
    n_rule_warp = int(np.count_nonzero(em["quad_rule_warp"]))
    q_viol = em["quad_rule_angle"] | em["quad_rule_aspect"] | em["quad_rule_warp"]
    n_viol = int(np.count_nonzero(q_viol)) + n_rule_tar

    qa = em["quad_angles_deg"].ravel()
    ta = em["tria_angles_deg"].ravel()
    all_angles = np.concatenate([qa, ta])

    return {
        "n_elements": n,
        "n_quads": nq,
        "n_trias": nt,
        # seed-paper indicators (percent); None when undefined (empty set)
        # fsum: the exactly rounded sum, so that the element order of a file format
        # does not change the last digit
        "eta_bar": 100.0 * math.fsum(em["quad_eta"].tolist()) / nq if nq else None,
        "xi": _pct(n_xi, n),
        "tau": 100.0 * (1.0 - nt / n) if n else None,
        "delta": _pct(n_irr_q + n_irr_t, n),
        "n_xi": n_xi,
        "n_irregular": n_irr_q + n_irr_t,
        "n_irregular_quads": n_irr_q,
        "n_irregular_trias": n_irr_t,
        "n_folded": int(np.count_nonzero(em["quad_folded"])),
        # class-rule counts
        "quads_angle_out_of_45_135": n_rule_angle,
        "quads_aspect_over_3": n_rule_qar,
        "trias_aspect_over_5": n_rule_tar,
        "quads_warp_over_10": n_rule_warp,
        "n_rule_violations": n_viol,  # elements violating >= 1 class rule
        # the same as percentages (of quads, of trias, of |T| for the total)
        "pct_quads_angle_out_of_45_135": _pct(n_rule_angle, nq),
        "pct_quads_aspect_over_3": _pct(n_rule_qar, nq),
        "pct_trias_aspect_over_5": _pct(n_rule_tar, nt),
        "pct_quads_warp_over_10": _pct(n_rule_warp, nq),
        "pct_rule_violations": _pct(n_viol, n),
        # extremes
        "min_angle_deg": _fmin(all_angles),
        "max_angle_deg": _fmax(all_angles),
        "min_quad_angle_deg": _fmin(qa),
        "max_quad_angle_deg": _fmax(qa),
        "min_tria_angle_deg": _fmin(ta),
        "max_tria_angle_deg": _fmax(ta),
        "max_quad_aspect": _fmax(em["quad_aspect"]),
        "max_tria_aspect": _fmax(em["tria_aspect"]),
        "max_warp_deg": _fmax(em["quad_warp_deg"]),
    }


def quality_summary(nodes, quads, trias) -> dict:
    """Mesh-level quality summary of a shell mesh.

    ``nodes`` (N, 2|3) floats, ``quads`` (Q, 4) and ``trias`` (T, 3) node
    indices (None or empty allowed).  Returns a dict of plain Python numbers:

    * ``n_elements`` (|T| = quads + trias), ``n_quads``, ``n_trias``
    * ``eta_bar``, ``xi``, ``tau``, ``delta`` (percent; None if undefined,
      i.e. no quads for eta_bar, no elements for the others)
    * ``n_xi`` (folded quads never count), ``n_irregular`` (+ ``_quads`` /
      ``_trias``), ``n_folded``
    * class rules: ``quads_angle_out_of_45_135`` (folded quads included),
      ``quads_aspect_over_3``, ``trias_aspect_over_5``,
      ``quads_warp_over_10``, ``n_rule_violations`` and their ``pct_*``
      counterparts (percent of quads / trias / all elements)
    * ``min_angle_deg``, ``max_angle_deg`` (+ per quad / tria),
      ``max_quad_aspect``, ``max_tria_aspect``, ``max_warp_deg`` (None if empty)
    """
    return summarize(element_metrics(nodes, quads, trias))


def worst_elements(nodes, quads, trias, n: int = 10, em: dict | None = None) -> dict:
    """The `n` shell elements with the smallest interior angle and the `n` with the
    largest aspect ratio: index (quads 0..Q-1, then trias Q..Q+T-1), kind, smallest and
    largest angle (deg), aspect ratio, centroid. What a surveyor looks at first.
    `em`: :func:`element_metrics` of the same elements, when already computed."""
    pts = as_nodes(nodes)
    q = as_conn(quads, 4, "quads")
    t = as_conn(trias, 3, "trias")
    em = element_metrics(pts, q, t) if em is None else em
    angles = [em["quad_angles_deg"], em["tria_angles_deg"]]
    lo = np.concatenate([a.min(axis=1) if len(a) else np.zeros(0) for a in angles])
    hi = np.concatenate([a.max(axis=1) if len(a) else np.zeros(0) for a in angles])
    aspect = np.concatenate([em["quad_aspect"], em["tria_aspect"]])
    n_quads = len(q)

    def entry(i: int) -> dict:
        corners = pts[q[i]] if i < n_quads else pts[t[i - n_quads]]
        return {"index": int(i), "kind": "quad" if i < n_quads else "tria",
                "min_angle_deg": float(lo[i]), "max_angle_deg": float(hi[i]),
                "aspect_ratio": float(aspect[i]), "centroid": [float(c) for c in corners.mean(axis=0)]}

    index = np.arange(len(lo))
    by_angle = np.lexsort((index, -aspect, lo))[:n]  # smallest angle first; ties: larger aspect, then order
    by_aspect = np.lexsort((index, lo, -aspect))[:n]
    return {"by_angle": [entry(i) for i in by_angle], "by_aspect": [entry(i) for i in by_aspect]}
