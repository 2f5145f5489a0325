"""The geometry model: plain data, no geometry kernel.

Every reader produces a `Model`; every later stage takes one. Ids are integers and
each kind of entity has its own id space (a rod and a plate may share an id).
Lengths are in the model's units (millimetres by default).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from mesher.sections import DEFAULT_PROFILE, STEEL, Material, Profile

PlateKind = Literal["regular", "web", "flange"]
OpeningShape = Literal["circle", "slot", "rounded_rectangle", "rectangle"]
RodKind = Literal["stiffener", "pillar"]

PLATE_KINDS: tuple[str, ...] = ("regular", "web", "flange")
OPENING_SHAPES: tuple[str, ...] = ("circle", "slot", "rounded_rectangle", "rectangle")
ROD_KINDS: tuple[str, ...] = ("stiffener", "pillar")

DEFAULT_TOLERANCE = 2.0
"""Modelling tolerance (mm): gaps and overlaps below it are closed by the repair."""

DEFAULT_THICKNESS = 10.0
"""Shell thickness (mm) given to plates whose input carries none (legacy `Surfaces`)."""

DEFAULT_ELEMENTS_ACROSS_WEB = 4


@dataclass(frozen=True)
class Point:
    id: int
    xyz: tuple[float, float, float]


@dataclass(frozen=True)
class Opening:
    """An opening in a plate, in the plate's local frame.

    Origin at corner 0, u along corner0->corner1, v along corner0->last corner.
    (x, y) is the centre along u and v, phi the rotation in degrees. a and b are
    the straight side lengths and r the corner radius (see `shape_of`).
    """

    x: float
    y: float
    phi: float
    a: float
    b: float
    r: float

    @property
    def shape(self) -> OpeningShape:
        return shape_of(self.a, self.b, self.r)

    @property
    def extent(self) -> tuple[float, float]:
        """Overall length and width before rotation."""
        return (self.a + 2 * self.r, self.b + 2 * self.r)


def shape_of(a: float, b: float, r: float) -> OpeningShape:
    if r == 0:
        return "rectangle"
    if a == 0 and b == 0:
        return "circle"
    if b == 0:
        return "slot"
    return "rounded_rectangle"


@dataclass(frozen=True)
class Plate:
    """A plate: a 3- or 4-corner loop of point ids.

    A 4-corner loop whose fourth corner lies off the plane of the first three is a
    warped plate. A web is split by the repair into `elements_across_web` strips
    along its short side. `legacy_strips` names the input strips a web was
    reassembled from (legacy input only).
    """

    id: int
    corners: tuple[int, ...]
    kind: PlateKind = "regular"
    thickness: float | None = None
    openings: tuple[Opening, ...] = ()
    legacy_strips: tuple[int, ...] = ()
    material: str = STEEL.name
    normal: tuple[float, float, float] | None = None
    """The side the shell normal must point to; None: the mesher's rule (docs/decks.md)."""


@dataclass(frozen=True)
class Rod:
    """A stiffener or pillar: becomes beam elements sharing nodes with the shells."""

    id: int
    points: tuple[int, int]
    kind: RodKind = "stiffener"
    profile: Profile = DEFAULT_PROFILE
    material: str = STEEL.name
    side: tuple[float, float, float] | None = None
    """The side of its plate the web stands on; None: against the plate's normal."""
    flange: tuple[float, float, float] | None = None
    """Where an angle's or bulb's flange points; None: along (second - first point) x web."""


@dataclass(frozen=True)
class ImprintLine:
    """A line the mesh must follow (no beam elements)."""

    id: int
    points: tuple[int, int]


@dataclass(frozen=True)
class ResponsePoint:
    """A load or measurement point that must become a mesh node."""

    id: int
    xyz: tuple[float, float, float]


@dataclass(frozen=True)
class Duplicate:
    """An entity given twice: `dropped` is merged into `kept` (the smaller id survives)."""

    dropped: str
    kept: str
    detail: str
    """How they match, e.g. "same corners at the same coordinates"."""
    area: float = 0.0
    """The area (mm2) the dropped entity added to the input (negative for an opening)."""

    def text(self) -> str:
        return f"{self.dropped} duplicates {self.kept} ({self.detail}): merged into {self.kept}"


@dataclass(frozen=True)
class MeshHints:
    target_size: float | None = None
    min_size: float | None = None
    max_size: float | None = None
    elements_across_web: int = DEFAULT_ELEMENTS_ACROSS_WEB


@dataclass(frozen=True)
class Model:
    points: dict[int, Point]
    plates: dict[int, Plate]
    rods: dict[int, Rod] = field(default_factory=dict)
    lines: dict[int, ImprintLine] = field(default_factory=dict)
    response_points: dict[int, ResponsePoint] = field(default_factory=dict)
    hints: MeshHints = MeshHints()
    materials: dict[str, Material] = field(default_factory=lambda: {STEEL.name: STEEL})
    """Named materials plates and rods refer to; steel is always there (and may be redefined)."""
    units: str = "mm"
    tolerance: float = DEFAULT_TOLERANCE
    name: str = "model"
    notes: tuple[str, ...] = ()
    """What the reader did to the input (for the report), e.g. webs reassembled."""
    duplicates: tuple[Duplicate, ...] = ()
    """Duplicates the reader had to merge already (legacy web strips given twice)."""
    sections: dict[str, str] = field(default_factory=dict)
    """How the input file names a kind of entity where that is not the kind ("plate" ->
    "Surfaces" in a legacy file)."""
    labels: dict[tuple[str, int], str] = field(default_factory=dict)
    """Single entities named otherwise still (a legacy web: after its SurfacesWithHoles frame)."""
    field_labels: dict[str, str] = field(default_factory=dict)
    """How the input file names a setting where that is not the native name (legacy keys)."""

    def with_tolerance(self, tolerance: float) -> "Model":
        return replace(self, tolerance=tolerance)

    def label(self, kind: str, ident: int) -> str:
        """The entity as the user's file names it: "plate 17", or "Surfaces 17" in a legacy file."""
        return self.labels.get((kind, ident)) or f"{self.sections.get(kind, kind)} {ident}"

    def field_label(self, name: str) -> str:
        return self.field_labels.get(name, name)

    def xyz(self, point_id: int) -> tuple[float, float, float]:
        return self.points[point_id].xyz
