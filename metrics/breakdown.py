"""Quality breakdown per source entity (plate, web, physical group, ...)."""

from __future__ import annotations

import numpy as np

from .quality import as_conn, element_metrics, summarize

__all__ = ["per_group"]


def _labels(groups, n: int, name: str):
    if groups is None:
        return np.full(n, None, dtype=object)
    g = np.asarray(groups).ravel()
    if len(g) != n:
        raise ValueError(f"{name} has {len(g)} entries for {n} elements")
    return g


def _key(v):
    return v.item() if isinstance(v, np.generic) else v


def per_group(nodes, quads, trias, quad_group, tria_group, em: dict | None = None) -> dict:
    """Quality summary (as :func:`metrics.quality.quality_summary`) per group.

    ``quad_group`` (Q,) / ``tria_group`` (T,) hold one label per element,
    e.g. the gmsh physical or geometrical tag of the source surface; ``None``
    puts all elements of that type under the key ``None``.  Returns
    ``{label: summary}`` sorted by label (labels as plain Python values).
    Per-element metrics are computed once for the whole mesh (or passed as `em`,
    :func:`metrics.quality.element_metrics` of the same elements).
    """
    q = as_conn(quads, 4, "quads")
    t = as_conn(trias, 3, "trias")
    qg = _labels(quad_group, len(q), "quad_group")
    tg = _labels(tria_group, len(t), "tria_group")
    em = element_metrics(nodes, q, t) if em is None else em
    ordered, qc, tc = _codes(qg, tg)
    q_split = _split(qc, len(ordered))
    t_split = _split(tc, len(ordered))
    return {
        lab: summarize(em, quad_mask=q_split[i], tria_mask=t_split[i])
        for i, lab in enumerate(ordered)
    }


def _codes(qg: np.ndarray, tg: np.ndarray):
    """(sorted distinct labels as plain values, code per quad, code per tria): one
    np.unique over the labels of both kinds, or, for labels numpy cannot order
    (None beside ints), one Python pass."""
    both = np.concatenate([qg, tg]) if len(qg) and len(tg) else (qg if len(qg) else tg)
    try:
        if len(qg) and len(tg) and qg.dtype != tg.dtype:
            raise TypeError("labels of two types")
        uniq, inverse = np.unique(both, return_inverse=True)
        ordered = [_key(v) for v in uniq]
        if len(set(ordered)) != len(ordered) or any(v is None for v in ordered):
            raise TypeError("labels numpy cannot tell apart")
        inverse = np.asarray(inverse, dtype=np.int64).reshape(-1)
        return ordered, inverse[:len(qg)], inverse[len(qg):]
    except TypeError:
        pass
    qlab = [_key(v) for v in qg]
    tlab = [_key(v) for v in tg]
    labels = set(qlab) | set(tlab)
    try:
        ordered = sorted(labels)
    except TypeError:  # mixed types (e.g. None and ints)
        ordered = sorted(labels, key=lambda v: (v is not None, str(type(v)), str(v)))
    code = {lab: i for i, lab in enumerate(ordered)}
    return (ordered, np.array([code[v] for v in qlab], dtype=np.int64),
            np.array([code[v] for v in tlab], dtype=np.int64))


def _split(codes: np.ndarray, n_groups: int) -> list:
    """Element indices of each group code 0..n_groups-1."""
    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(n_groups + 1))
    return [order[bounds[i]:bounds[i + 1]] for i in range(n_groups)]
