"""The plan's structured faces, meshed by the adapter itself (netgen has no
transfinite meshing): the face's netgen elements are replaced by the grid spanned
by the nodes netgen put on its four sides (`structure_faces`).

The sides' nodes are netgen's own (the plan's divisions as fixed partitions), so the
grid is conforming with the neighbours. A face one element across (a web strip)
gets no inner nodes: its quads join the two long sides' nodes pairwise. Inner nodes
(transfinite interpolation of the sides) are made on plane faces in space and on
curved faces in their (u, v), mapped onto the surface (`FaceSurface`, given by the
worker); without it curved faces keep netgen's elements. Numpy only.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from ...manifest import Manifest
from ...plan import MeshPlan, Patch

PLANE_TOLERANCE = 1e-6
"""A face is plane when its side nodes lie within this x its size of their mean plane."""
UV_TOLERANCE = 1e-5
"""A curved face's (u, v) are used when they give its side nodes back within this x its size."""


@dataclass
class Structured:
    coords: np.ndarray
    quads: np.ndarray
    quad_face: np.ndarray
    quad_normal: np.ndarray
    trias: np.ndarray
    tria_face: np.ndarray
    tria_normal: np.ndarray
    faces: list[int] = field(default_factory=list)
    """The faces meshed structured."""
    skipped: dict[int, str] = field(default_factory=dict)
    """Planned structured faces left to netgen, and why."""


class FaceSurface:
    """A curved face's parametrisation as the worker knows it (the interface only)."""

    def uv(self, face: int, nodes: np.ndarray) -> np.ndarray | None:
        """(k, 2) (u, v) of the face's nodes, or None where they are not known one to one."""
        raise NotImplementedError

    def points(self, face: int, uv: np.ndarray) -> np.ndarray:
        """(k, 3) the face's surface at (u, v)."""
        raise NotImplementedError


def edge_chains(seg_nodes: np.ndarray, seg_edge: np.ndarray) -> dict[int, list[int]]:
    """Edge -> its nodes in order along it (from one end, either)."""
    by_edge: dict[int, list[tuple[int, int]]] = defaultdict(list)
    for (a, b), e in zip(seg_nodes.tolist(), seg_edge.tolist()):
        by_edge[e].append((a, b))
    chains = {}
    for e, pairs in by_edge.items():
        nxt: dict[int, list[int]] = defaultdict(list)
        for a, b in pairs:
            nxt[a].append(b)
            nxt[b].append(a)
        ends = sorted(n for n, ns in nxt.items() if len(ns) == 1)
        if len(ends) != 2:
            continue
        chain, prev = [ends[0]], None
        while len(chain) <= len(pairs):
            step = [n for n in nxt[chain[-1]] if n != prev]
            if not step:
                break
            prev = chain[-1]
            chain.append(step[0])
        if len(chain) == len(pairs) + 1:
            chains[e] = chain
    return chains


def side_chain(side: tuple[int, ...], chains: dict[int, list[int]]) -> list[int] | None:
    """The nodes along a side (its edges in walking order), from one corner to the other."""
    if any(e not in chains for e in side):
        return None
    out = list(chains[side[0]])
    if len(side) > 1:
        nxt = chains[side[1]]
        if out[0] in (nxt[0], nxt[-1]):
            out.reverse()
    for e in side[1:]:
        c = chains[e]
        if c[0] == out[-1]:
            out += c[1:]
        elif c[-1] == out[-1]:
            out += c[::-1][1:]
        else:
            return None
    return out


def patch_loop(patch: Patch, chains: dict[int, list[int]]):
    """The four side chains as a loop: bottom (A->B), right (B->C), top (C->D), left
    (D->A), bottom and top being the long sides; None when they do not close."""
    l0, l1 = (side_chain(s, chains) for s in patch.long_sides)
    h0, h1 = (side_chain(s, chains) for s in patch.height_sides)
    if None in (l0, l1, h0, h1):
        return None
    right = h0 if l0[-1] in (h0[0], h0[-1]) else h1
    left = h1 if right is h0 else h0
    if right[0] != l0[-1]:
        right = right[::-1]
    top = l1 if l1[0] == right[-1] else l1[::-1]
    if left[0] != top[-1]:
        left = left[::-1]
    if not (l0[-1] == right[0] and right[-1] == top[0] and top[-1] == left[0] and left[-1] == l0[0]):
        return None
    return l0, right, top, left


def grid(coords: np.ndarray, loop, next_id: int, values=None):
    """The node ids (n + 1, m + 1) of the grid on a loop and the interpolated values of
    its new inner nodes (transfinite interpolation, at the sides' arc-length fractions),
    numbered from `next_id`. `values(node ids)` gives what is interpolated (default:
    the coordinates; for a curved face its (u, v))."""
    bottom, right, top, left = loop
    n, m = len(bottom) - 1, len(right) - 1
    if len(top) - 1 != n or len(left) - 1 != m:
        return None
    ids = np.zeros((n + 1, m + 1), dtype=np.int64)
    ids[:, 0] = bottom
    ids[n, :] = right
    ids[:, m] = top[::-1]
    ids[0, :] = left[::-1]
    if n < 2 or m < 2:
        return ids, np.zeros((0, 3))
    p = lambda k: coords[np.asarray(k) - 1]  # noqa: E731  (netgen point numbers are 1-based)
    s = _fractions(p(ids[:, 0]), p(ids[:, m]))
    u = _fractions(p(ids[0, :]), p(ids[n, :]))
    v = values or p
    b, t, lft, r = v(ids[:, 0]), v(ids[:, m]), v(ids[0, :]), v(ids[n, :])
    new = []
    for i in range(1, n):
        for j in range(1, m):
            si, uj = s[i], u[j]
            point = ((1 - uj) * b[i] + uj * t[i] + (1 - si) * lft[j] + si * r[j]
                     - ((1 - si) * (1 - uj) * b[0] + si * (1 - uj) * b[n] + (1 - si) * uj * t[0] + si * uj * t[n]))
            ids[i, j] = next_id + len(new)
            new.append(point)
    return ids, np.array(new).reshape(len(new), b.shape[1])


def _fractions(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The mean arc-length fractions of two opposite node rows."""
    def frac(x):
        d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))])
        return d / d[-1] if d[-1] > 0 else np.linspace(0, 1, len(x))
    return 0.5 * (frac(a) + frac(b))


def is_plane(points: np.ndarray) -> bool:
    centre = points.mean(axis=0)
    size = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) or 1.0
    _, sv, _ = np.linalg.svd(points - centre, full_matrices=False)
    return bool(sv[-1] / np.sqrt(len(points)) <= PLANE_TOLERANCE * size)


def structure_faces(plan: MeshPlan, manifest: Manifest, arrays: dict, aspect_limit: float = 3.0,
                    surface: "FaceSurface | None" = None) -> Structured:
    """`arrays` (the worker's, netgen point numbers) with each structured face of the plan
    meshed as its grid; the faces that could not be are left to netgen, with the reason.
    A grid with inner nodes and elements longer than `aspect_limit` x their width is not
    made (a strip one element across is made whatever its elements' aspect: the web
    rule comes first). A curved face gets its inner nodes through `surface` (its nodes'
    (u, v) and the surface's points there), or is left to netgen without it."""
    coords = arrays["coords"]
    chains = edge_chains(arrays["seg_nodes"], arrays["seg_edge"])
    quads, qface, qnormal = arrays["quads"], arrays["quad_face"], arrays["quad_normal"]
    trias, tface, tnormal = arrays["trias"], arrays["tria_face"], arrays["tria_normal"]
    new_coords, new_quads, new_faces, new_normals = [], [], [], []
    done, skipped = [], {}
    next_id = len(coords) + 1
    for patch in plan.structured:
        loop = patch_loop(patch, chains)
        made = grid(coords, loop, next_id) if loop is not None else None
        if made is None:
            skipped[patch.face] = "netgen's side nodes do not pair up"
            continue
        ids, inner = made
        side = np.unique(np.concatenate([ids[:, 0], ids[:, -1], ids[0, :], ids[-1, :]]))
        if len(inner) and not is_plane(coords[side - 1]):
            uv = surface.uv(patch.face, side) if surface is not None else None
            if uv is None:
                skipped[patch.face] = "curved, with nodes inside"
                continue
            size = float(np.linalg.norm(np.ptp(coords[side - 1], axis=0)))
            if np.max(np.linalg.norm(surface.points(patch.face, uv) - coords[side - 1], axis=1)) > UV_TOLERANCE * size:
                skipped[patch.face] = "curved, and its (u, v) do not give its side nodes back"
                continue
            lookup = dict(zip(side.tolist(), uv))
            _, inner_uv = grid(coords, loop, next_id, lambda k: np.array([lookup[int(i)] for i in np.ravel(k)]))
            inner = surface.points(patch.face, inner_uv)
        cells = np.stack([ids[:-1, :-1], ids[1:, :-1], ids[1:, 1:], ids[:-1, 1:]], axis=-1).reshape(-1, 4)
        if len(inner) and aspect_limit > 0 and _worst_aspect(np.concatenate([coords] + new_coords + [inner]),
                                                             cells) > aspect_limit:
            skipped[patch.face] = f"its grid would have elements more than {aspect_limit:g} x longer than wide"
            continue
        normal = _face_normal(patch.face, qface, qnormal, tface, tnormal)
        if normal is None:
            skipped[patch.face] = "no netgen elements to take its normal from"
            continue
        new_coords.append(inner)
        new_quads.append(cells)
        new_faces.append(np.full(len(cells), patch.face, dtype=np.int64))
        new_normals.append(np.repeat(normal[None, :], len(cells), axis=0))
        next_id += len(inner)
        done.append(patch.face)
    keep_q = ~np.isin(qface, done)
    keep_t = ~np.isin(tface, done)
    quads = np.concatenate([quads[keep_q]] + new_quads).reshape(-1, 4)
    qface_all = np.concatenate([qface[keep_q]] + new_faces)
    qnormal_all = np.concatenate([qnormal[keep_q]] + new_normals).reshape(-1, 3)
    order = np.argsort(qface_all, kind="stable")
    return Structured(
        coords=np.concatenate([coords] + new_coords).reshape(-1, 3),
        quads=quads[order], quad_face=qface_all[order], quad_normal=qnormal_all[order],
        trias=trias[keep_t], tria_face=tface[keep_t], tria_normal=tnormal[keep_t],
        faces=done, skipped=skipped,
    )


def _worst_aspect(coords: np.ndarray, cells: np.ndarray) -> float:
    p = coords[cells - 1]
    sides = np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2)
    shortest = sides.min(axis=1)
    if np.any(shortest <= 0):
        return float("inf")
    return float((sides.max(axis=1) / shortest).max())


def _face_normal(face: int, qface, qnormal, tface, tnormal) -> np.ndarray | None:
    """The mean of the worker's normals on the face (its elements, before replacing them)."""
    normals = np.concatenate([qnormal[qface == face], tnormal[tface == face]])
    if not len(normals):
        return None
    n = normals.mean(axis=0)
    length = np.linalg.norm(n)
    return n / length if length > 0 else None
