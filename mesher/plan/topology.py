"""The BREP's topology in manifest terms, as the plan needs it: which edges bound
each face, which vertices end each edge, and the edge's tangents at its ends.

An engine fills it from its own view of the BREP (`mesher.engines.gmsh.match`);
everything is keyed by manifest indices, so the plan never sees an engine's tags.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Topology:
    face_edges: dict[int, list[int]]
    """Face -> its boundary edges, in the order the engine walks them."""
    edge_vertices: dict[int, tuple[int, ...]]
    """Edge -> its end vertices (start, end); one vertex for a closed edge."""
    edge_tangents: dict[int, tuple[np.ndarray, np.ndarray] | None] | None
    """Edge -> unit tangents at its start and end, pointing along the edge
    (None where the edge has no tangent at an end); None once dropped (`drop_tangents`)."""
    edge_faces: dict[int, list[int]] = field(default_factory=dict)
    """Edge -> the faces it bounds (derived from `face_edges` when not given)."""

    _worked_out: dict = field(default_factory=dict, repr=False, compare=False)

    def once(self, kind: str, key, make):
        """What `make()` gives, made the first time (`kind`, `key`) is asked for: what the
        plan works out from this topology and its manifest that several of its steps
        need (30 x 30 grid: the far edges of each notched strip, three times)."""
        done = self._worked_out.setdefault(kind, {})
        if key not in done:
            done[key] = make()
        return done[key]

    def forget_worked_out(self) -> None:
        """Drop what `once` kept: it serves one plan's steps."""
        self._worked_out.clear()

    def drop_tangents(self) -> None:
        """The plan is made, and only it asks for tangents: let them go (30 x 30 grid:
        109,000 pairs of arrays, 19 MB of the meshing process while it meshes). Asked
        for again, `edge_tangents` is None and fails at once. (Their tuples, kept by `once`,
        went with `forget_worked_out` at the plan's end.)"""
        self.edge_tangents = None

    def tangent_tuples(self) -> dict[int, tuple[tuple[float, float, float], tuple[float, float, float]] | None]:
        """`edge_tangents` as tuples of floats: the plan takes dot products of them by the
        thousand, which numpy's call overhead dominates."""
        def floats(v) -> tuple[float, ...]:
            return tuple(v.tolist() if isinstance(v, np.ndarray) and v.dtype == np.float64 else map(float, v))

        def make():
            return {e: None if t is None else (floats(t[0]), floats(t[1])) for e, t in self.edge_tangents.items()}
        return self.once("tangent tuples", None, make)

    def __post_init__(self):
        if not self.edge_faces:
            for face, edges in self.face_edges.items():
                for edge in edges:
                    self.edge_faces.setdefault(edge, []).append(face)
