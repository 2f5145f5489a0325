"""Even boundaries for faces meshed into quads (`even_boundaries`).

A face can be split into quads only when the number of mesh segments around it is
even (each quad has four sides; every inner side is shared by two quads). gmsh's
recombination leaves a triangle, and often a row of them, in a face whose count is
odd. Structured faces are even by construction (opposite sides equal). For the others,
once the curves' counts are known, one more segment on a chosen edge makes its faces'
parity flip: an edge between two odd faces mends both, an edge of one face only (a free
edge, or the foot of a web embedded in the plate below it) mends that face. Edges whose
count a rule fixes (web heights, structured sides, manifest divisions) are never
touched, and no change may make more faces odd than it mends.

The gmsh engine applies it when asked (`even_boundaries: 1`); it is off by default,
because on G2 it gave more triangles, not fewer (see `GmshSettings.even_boundaries`).
"""
from __future__ import annotations

from collections.abc import Iterable

from .topology import Topology


def odd_faces(topology: Topology, counts: dict[int, int], faces: Iterable[int]) -> set[int]:
    return {f for f in faces if sum(counts.get(e, 0) for e in topology.face_edges.get(f, [])) % 2}


def even_boundaries(topology: Topology, counts: dict[int, int], faces: Iterable[int], fixed: set[int],
                    length: dict[int, float]) -> dict[int, int]:
    """Edge -> its new segment count (one more), chosen greedily in face order so that
    fewer of `faces` have an odd boundary count; faces outside `faces` (structured ones)
    must keep their parity, so an edge of theirs is never chosen."""
    meshed = set(faces)
    odd = odd_faces(topology, counts, meshed)
    bumped: dict[int, int] = {}
    for face in sorted(odd):
        if face not in odd:
            continue
        best, best_key = None, None
        for edge in topology.face_edges.get(face, []):
            if edge in fixed or edge in bumped or counts.get(edge, 0) < 1:
                continue
            if topology.face_edges[face].count(edge) != 1:  # a seam: one more segment adds two here
                continue
            neighbours = set(topology.edge_faces.get(edge, []))
            if not neighbours <= meshed:
                continue
            mended = sum(1 for f in neighbours if f in odd)
            spoiled = len(neighbours) - mended
            gain = mended - spoiled
            if gain <= 0:
                continue
            # most faces mended, then the longest edge (the smallest change of element length)
            key = (gain, length.get(edge, 0.0) / (counts[edge] + 1), -edge)
            if best_key is None or key > best_key:
                best, best_key = edge, key
        if best is None:
            continue
        bumped[best] = counts[best] + 1
        odd ^= set(topology.edge_faces.get(best, []))
    return bumped
