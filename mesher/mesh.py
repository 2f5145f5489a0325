"""The mesh data model every backend returns and every exporter reads.

One plain structure (in the spirit of meshio's Mesh): node coordinates, shell and
beam connectivity (0-based node indices) and, per element, the index of the
`Group` (source entity) it belongs to. Groups carry the input's ids through to
every export: `plate:17`, `rod:3`, `line:5`, `point:126`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .sections import STEEL, Material, Profile


@dataclass(frozen=True)
class Group:
    kind: str
    """"plate", "rod", "line" or "point"."""
    id: int
    thickness: float | None = None
    """Shell thickness for plates; None otherwise."""
    material: str = STEEL.name
    profile: Profile | None = None
    """The section of a rod group (None: `sections.DEFAULT_PROFILE`)."""

    @property
    def name(self) -> str:
        return f"{self.kind}:{self.id}"


@dataclass
class ShellMesh:
    nodes: np.ndarray
    """(N, 3) float64 coordinates."""
    quads: np.ndarray
    """(Q, 4) int64 node indices, counter-clockwise about the face normal."""
    trias: np.ndarray
    """(T, 3) int64 node indices."""
    beams: np.ndarray
    """(B, 2) int64 node indices of 2-node beam elements (rods)."""
    groups: list[Group]
    quad_group: np.ndarray
    """(Q,) int64 index into `groups`."""
    tria_group: np.ndarray
    beam_group: np.ndarray
    point_nodes: dict[int, int] = field(default_factory=dict)
    """Response point id -> node index."""
    quad_face: np.ndarray | None = None
    """(Q,) manifest face index of each quad (provenance down to the BREP face)."""
    tria_face: np.ndarray | None = None
    beam_edge: np.ndarray | None = None
    line_edges: dict[int, np.ndarray] = field(default_factory=dict)
    """Imprint line id -> (L, 2) node index pairs of the mesh edges along it."""
    materials: dict[str, Material] = field(default_factory=lambda: {STEEL.name: STEEL})
    """Every material a group names, by name."""
    beam_web: np.ndarray | None = None
    """(B, 3) unit vectors across each beam: the way its web stands (the section's first axis).
    None (a mesh built by hand): the decks take the global axis least aligned with the beam."""
    beam_flange: np.ndarray | None = None
    """(B, 3) unit vectors perpendicular to the beam and its web: where a flange points."""
    beam_plate_offset: np.ndarray | None = None
    """(B,) distance (mm) from the beam's nodes (the plate's mid-plane) to the plate face its
    web stands on: half the attached plate's thickness; 0 for a beam on no plate (a pillar),
    whose section is centred on its nodes."""
    plate_sides: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    """(plate id, side k) -> sorted node indices on side k of the plate (from its corner k to
    corner k + 1, 1-based, as the input lists them)."""

    @property
    def n_shells(self) -> int:
        return len(self.quads) + len(self.trias)

    @staticmethod
    def empty() -> "ShellMesh":
        z2 = np.zeros((0,), dtype=np.int64)
        return ShellMesh(
            nodes=np.zeros((0, 3)),
            quads=np.zeros((0, 4), dtype=np.int64),
            trias=np.zeros((0, 3), dtype=np.int64),
            beams=np.zeros((0, 2), dtype=np.int64),
            groups=[],
            quad_group=z2,
            tria_group=z2.copy(),
            beam_group=z2.copy(),
        )
