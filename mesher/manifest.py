"""The manifest: the contract between the geometry stage and any mesher.

It is defined here, on the mesher's side, because it says what a mesher needs.
`shipcad` writes it next to `geometry.brep`; a mesher needs nothing else.

Numbering: faces, edges and vertices are listed in the order OpenCASCADE's
`TopExp::MapShapes` numbers them on the BREP's root shape (1-based): FreeCAD's
Face1, Edge1, Vertex1, ... Faces come in meshing order. gmsh's OCC importer numbers
faces and edges the same way but its vertices in another order, so every entity
also carries a centre point (face centroid, edge midpoint, vertex position) and a
size, and a reader matches by position where the numbers disagree.

Roles:
- face roles: "regular", "warped", "flange", "web_strip" (then `web` says which
  web, which strip k of n).
- edge roles (an edge may have several): "plate_boundary", "rod", "imprint_line",
  "virtual_stiffener", "triangle_split" (from a triangular plate's incentre to a side:
  three quads instead of a triangle), "opening", "web_strip_boundary" (a long edge between two
  strips of a web), "web_height" (an edge across one web strip: meshed with
  exactly `divisions` elements).
- vertex roles: "corner", "response_point", "rod_end".
"""
from __future__ import annotations

import itertools
import json
import math
import operator
import pickle
import re
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path

from .resources import collector_paused
from .sections import DEFAULT_PROFILE, STEEL, Material, Profile, profile_problem

FORMAT = "shipcad-manifest"
VERSION = 1

FACE_ROLES = ("regular", "warped", "flange", "web_strip")
EDGE_ROLES = (
    "plate_boundary",
    "rod",
    "imprint_line",
    "virtual_stiffener",
    "triangle_split",
    "opening",
    "web_strip_boundary",
    "web_height",
)
VERTEX_ROLES = ("corner", "response_point", "rod_end")
SOURCE_KINDS = ("plate", "rod", "line", "point", "response_point", "web_split")


def _pickled_by_fields(cls):
    """`cls` pickled as a call of itself with its fields' values: what pickle does by
    default for a class with slots (a dict of them per object, set back one by one) took
    2.6 s to write and 3.6 s to read on the 30 x 30 grid's 260,000 entities, and a large
    model's manifest crosses two pipes on the way to the mesher (1.2 s and 2.2 s so)."""
    values = operator.attrgetter(*(f.name for f in fields(cls)))

    def __reduce__(self):
        return cls, values(self)

    cls.__reduce__ = __reduce__
    cls._field_values = staticmethod(values)
    return cls


class ManifestError(ValueError):
    """The manifest is missing, unreadable or does not describe its BREP."""


@_pickled_by_fields
@dataclass(frozen=True, slots=True)
class Source:
    kind: str
    id: int


@_pickled_by_fields
@dataclass(frozen=True, slots=True)
class WebStrip:
    web: int
    strip: int
    of: int


@_pickled_by_fields
@dataclass(slots=True)
class FaceEntry:
    index: int
    sources: list[Source]
    role: str
    thickness: float
    target_size: float
    order: int
    """Meshing order: faces are meshed by ascending `order`."""
    area: float
    centroid: list[float]
    web: WebStrip | None = None
    eta: float | None = None
    """The paper's quad quality of the face's own outline (None for non-quads)."""
    embedded_edges: list[int] = field(default_factory=list)
    """Edges lying inside the face (INTERNAL in the BREP): the mesh must follow them."""
    embedded_vertices: list[int] = field(default_factory=list)
    """Vertices inside the face on their own (response points): they must be nodes."""


@_pickled_by_fields
@dataclass(slots=True)
class EdgeEntry:
    index: int
    sources: list[Source]
    roles: list[str]
    length: float
    midpoint: list[float]
    divisions: int | None = None
    """Exact number of elements along this edge, where the rules fix it."""
    rod: int | None = None
    """The rod this edge is a piece of: it becomes beam elements."""


@_pickled_by_fields
@dataclass(slots=True)
class VertexEntry:
    index: int
    xyz: list[float]
    sources: list[Source] = field(default_factory=list)
    roles: list[str] = field(default_factory=list)


@dataclass
class MeshSizes:
    target_size: float
    min_size: float
    max_size: float
    elements_across_web: int = 4


@dataclass
class PlateEntry:
    """What the decks need of an input plate beyond its faces."""

    id: int
    material: str = STEEL.name
    normal: list[float] | None = None
    """The side the plate's shell normal must point to (its dot product with the normal > 0);
    None: the mesher's rule (docs/decks.md)."""
    corners: list[list[float]] = field(default_factory=list)
    """The corner loop (xyz, input order): side k runs from corner k to corner k+1."""


@dataclass
class RodEntry:
    """What the decks need of an input rod: its profile, material and how it stands."""

    id: int
    kind: str = "stiffener"
    material: str = STEEL.name
    profile: Profile = DEFAULT_PROFILE
    side: list[float] | None = None
    """The side of its plate the web stands on (dot product with the web > 0); None: the
    side opposite the plate's normal."""
    flange: list[float] | None = None
    """Where an angle's or bulb's flange points; None: along t x web (t: first to second point)."""
    points: list[list[float]] = field(default_factory=list)
    """Its two ends (xyz, input order)."""


@dataclass
class StepFace:
    name: str
    """The face's name in the STEP file: `<plates>/face:<index>`, `.<piece>` added where
    the BREP face was split to put its inner edges and vertices on boundaries."""
    face: int
    """The BREP face (manifest index) this STEP face is, or is a piece of."""


@dataclass
class StepFaces:
    """How to find each face of `file` (the STEP): by its name, which is unique; `faces`
    lists them in the order they were written, which readers do not keep (OCCT's
    regroups the shells)."""
    file: str
    faces: list[StepFace]
    lookup: str = "name"
    left_inside: int = 0
    """Inner edges and vertices the split could not put on a face boundary: the STEP lacks them."""


@dataclass
class Manifest:
    units: str
    tolerance: float
    sizes: MeshSizes
    faces: list[FaceEntry]
    edges: list[EdgeEntry]
    vertices: list[VertexEntry]
    geometry: str = "geometry.brep"
    model: str = "model"
    valid_brep_sha256: str | None = None
    """SHA-256 of the geometry file's bytes, where its writer checked it valid
    (BRepCheck_Analyzer): a mesher may skip that check when the digest matches."""
    materials: list[Material] = field(default_factory=list)
    """Named materials; absent in older manifests: everything is steel (`sections.STEEL`)."""
    plates: list[PlateEntry] = field(default_factory=list)
    rods: list[RodEntry] = field(default_factory=list)
    step: StepFaces | None = None
    """The STEP file's faces and the BREP faces they are (pieces of); absent without a STEP."""
    format: str = FORMAT
    version: int = VERSION

    def __reduce__(self):
        """Pickled with its faces, edges and vertices as rows of field values, taken by
        `map` without a call back into Python per entity (each entity's own `__reduce__`
        was 0.88 s of the 30 x 30 grid's pickling, on the repair child's path to the
        mesher); unpickled by calling each class on its rows, as that `__reduce__` is."""
        state = dict(self.__dict__)
        rows = {name: list(map(kind._field_values, state.pop(name))) for name, kind in _ENTITY_LISTS}
        return _manifest_from_rows, (state, rows)

    def face(self, index: int) -> FaceEntry:
        return self.faces[index - 1]

    def edge(self, index: int) -> EdgeEntry:
        return self.edges[index - 1]

    def vertex(self, index: int) -> VertexEntry:
        return self.vertices[index - 1]

    def material(self, name: str) -> Material:
        for m in self.materials:
            if m.name == name:
                return m
        if name == STEEL.name:
            return STEEL
        raise KeyError(name)

    def to_dict(self) -> dict:
        """What `dataclasses.asdict` gives, without its deep copy of every number (a 30 x 30
        grid's manifest took 10 s that way)."""
        return _plain(self)

    def dumps(self) -> str:
        """The manifest as JSON, one face, edge or vertex per line: as easy to read and
        diff as an indented file, and written by the json module's C encoder (an indent
        makes it fall back to Python: 2.6 s against 1.4 s on the 30 x 30 grid)."""
        return "".join(self.json_chunks())

    def dump(self, stream) -> None:
        """`dumps` written to the text stream a chunk at a time (`json_chunks`)."""
        for chunk in self.json_chunks():
            stream.write(chunk)

    def json_chunks(self, per_chunk: int | None = None):
        """The text of `dumps` in pieces, `per_chunk` entities at a time: each entity is
        made a plain dict and encoded only when its chunk is, so the whole manifest is
        never held a second time as dicts and as text (the 30 x 30 grid's repair child grew
        by 330 MB while it wrote manifest.json so, the run's peak)."""
        return entity_chunks(((f.name, getattr(self, f.name)) for f in fields(self)), per_chunk)


ENTITIES_PER_CHUNK = 4096
"""Entities `entity_chunks` encodes at a time."""


def entity_chunks(items, per_chunk: int | None = None):
    """The JSON text of an object of `items` ((key, value) pairs; values plain or
    dataclasses) in pieces, each item of a top-level list of objects on a line of its own,
    `per_chunk` of them made plain and encoded at a time."""
    per_chunk = per_chunk or ENTITIES_PER_CHUNK
    yield "{\n"
    for k, (key, value) in enumerate(items):
        head = ("" if k == 0 else ",\n") + f" {json.dumps(key)}: "
        if not (isinstance(value, list) and value and all(_plain_as_dict(v) for v in value)):
            yield head + json.dumps(_plain(value))
            continue
        yield head + "[\n  "
        for start in range(0, len(value), per_chunk):
            text = ",\n  ".join(json.dumps(_plain(v)) for v in value[start:start + per_chunk])
            yield text if start == 0 else ",\n  " + text
        yield "\n ]"
    yield "\n}\n"


def _plain_as_dict(value) -> bool:
    """Whether `_plain(value)` is a dict (what goes one per line)."""
    return isinstance(value, dict) or (is_dataclass(value) and not isinstance(value, type))


def entity_lines(data: dict) -> str:
    """`data` as JSON with each item of its top-level lists of objects on a line of its own."""
    return "".join(entity_chunks(data.items()))


_FIELDS: dict[type, tuple[str, ...]] = {}


def _plain(value):
    """Dataclasses as dicts, lists and tuples as new lists / tuples, all else as it is
    (the manifest's leaves are numbers, strings and None)."""
    kind = type(value)
    if kind in (int, float, str, bool) or value is None:
        return value
    if kind is list:
        return [_plain(v) for v in value]
    names = _FIELDS.get(kind)
    if names is None:
        if not is_dataclass(value):
            return _other(value)
        names = _FIELDS[kind] = tuple(f.name for f in fields(value))
    return {name: _plain(getattr(value, name)) for name in names}


def _other(value):
    """A value of another kind, as `dataclasses.asdict` would copy it."""
    if isinstance(value, tuple):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, dict):
        return {_plain(k): _plain(v) for k, v in value.items()}
    import copy

    return copy.deepcopy(value)


class _Shared:
    """One object for each distinct source, role string and list of them of a manifest: a
    large model's 260,000 entities name a few thousand plates and a dozen roles, and a
    copy of each per entity was a third of the manifest's memory (slots take most of the
    rest); a list per entity of the same few thousand sources, of the same dozen sets of
    roles and of no embedded edges was another 45 MB of the 30 x 30 grid's meshing
    process (`share_equal_lists`)."""

    def __init__(self):
        self.sources: dict[tuple, Source] = {}
        self.strings: dict[str, str] = {}
        self.lists: dict[tuple, list] = {}

    def source_list(self, items) -> list:
        out = []
        for s in items:
            key = (s["kind"], int(s["id"]))
            known = self.sources.get(key)
            if known is None:
                known = self.sources[key] = Source(kind=self.string(key[0]), id=key[1])
            out.append(known)
        return self.same(out)

    def string_list(self, items) -> list:
        return self.same([self.string(x) for x in items])

    def string(self, text: str) -> str:
        return self.strings.setdefault(text, text)

    def same(self, items: list) -> list:
        """The one list of this content (sources, strings or indices: they never compare
        equal across kinds but for the empty list, the same for all)."""
        return self.lists.setdefault(tuple(items), items)


def share_equal_lists(manifest: Manifest) -> Manifest:
    """`manifest` with every entity's sources, roles and embedded edges and vertices one
    list object for each distinct content, as `from_dict` reads them: pickled, a shared
    list goes once, and so unpickles once (the repair child's manifest, on its way to
    the meshing process). The entities' lists are read, never changed in place, so
    sharing them is safe; a caller that wants to change one gives the entity a new list."""
    shared = _Shared()
    for face in manifest.faces:
        face.sources = shared.same(face.sources)
        face.embedded_edges = shared.same(face.embedded_edges)
        face.embedded_vertices = shared.same(face.embedded_vertices)
    for entity in itertools.chain(manifest.edges, manifest.vertices):
        entity.sources = shared.same(entity.sources)
        entity.roles = shared.same(entity.roles)
    return manifest


def from_dict(data: dict) -> Manifest:
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ManifestError(f"not a {FORMAT} file")
    if data.get("version") != VERSION:
        raise ManifestError(f"manifest version {data.get('version')!r} is not supported (expected {VERSION})")
    shared = _Shared()
    try:
        faces = [
            FaceEntry(
                index=f["index"],
                sources=shared.source_list(f["sources"]),
                role=shared.string(f["role"]),
                thickness=f["thickness"],
                target_size=f["target_size"],
                order=f["order"],
                area=f["area"],
                centroid=f["centroid"],
                web=WebStrip(**f["web"]) if f.get("web") else None,
                eta=f.get("eta"),
                embedded_edges=shared.same(list(f.get("embedded_edges", []))),
                embedded_vertices=shared.same(list(f.get("embedded_vertices", []))),
            )
            for f in data["faces"]
        ]
        edges = [
            EdgeEntry(
                index=e["index"],
                sources=shared.source_list(e["sources"]),
                roles=shared.string_list(e["roles"]),
                length=e["length"],
                midpoint=e["midpoint"],
                divisions=e.get("divisions"),
                rod=e.get("rod"),
            )
            for e in data["edges"]
        ]
        vertices = [
            VertexEntry(
                index=v["index"], xyz=v["xyz"], sources=shared.source_list(v.get("sources", [])),
                roles=shared.string_list(v.get("roles", [])),
            )
            for v in data["vertices"]
        ]
        manifest = Manifest(
            units=data["units"],
            tolerance=data["tolerance"],
            sizes=MeshSizes(**data["sizes"]),
            faces=faces,
            edges=edges,
            vertices=vertices,
            geometry=data.get("geometry", "geometry.brep"),
            model=data.get("model", "model"),
            valid_brep_sha256=data.get("valid_brep_sha256"),
            materials=[Material(name=m["name"], E=m["E"], nu=m["nu"], rho=m["rho"],
                                yield_stress=m.get("yield_stress")) for m in data.get("materials", [])],
            plates=[PlateEntry(id=p["id"], material=p.get("material", STEEL.name), normal=p.get("normal"),
                               corners=list(p.get("corners", []))) for p in data.get("plates", [])],
            rods=[RodEntry(id=r["id"], kind=r.get("kind", "stiffener"), material=r.get("material", STEEL.name),
                           profile=Profile(**r["profile"]) if r.get("profile") else DEFAULT_PROFILE,
                           side=r.get("side"), flange=r.get("flange"), points=list(r.get("points", [])))
                      for r in data.get("rods", [])],
            step=_step_faces(data.get("step")),
        )
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        raise ManifestError(f"manifest entry is malformed: {exc}") from None
    for kind, items in (("face", faces), ("edge", edges), ("vertex", vertices)):
        for position, item in enumerate(items, start=1):
            if item.index != position:
                raise ManifestError(f"{kind} {item.index} is listed at position {position}")
    check_values(manifest)
    return manifest


def _step_faces(data) -> StepFaces | None:
    if data is None:
        return None
    return StepFaces(file=data["file"], lookup=data.get("lookup", "name"), left_inside=int(data.get("left_inside", 0)),
                     faces=[StepFace(name=str(f["name"]), face=int(f["face"])) for f in data["faces"]])


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _point(value) -> bool:
    return isinstance(value, (list, tuple)) and len(value) == 3 and all(_number(v) for v in value)


def _count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def check_geometry_name(name) -> None:
    """The geometry is the folder's own file: a plain file name, nothing that leads elsewhere."""
    if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name \
            or "\0" in name or name != name.strip():
        raise ManifestError(f"geometry {name!r} is not a plain file name in the manifest's folder")


def check_values(manifest: Manifest) -> None:
    """Every value a mesher relies on is of its kind and in range; the first that is not is named."""
    check_geometry_name(manifest.geometry)
    digest = manifest.valid_brep_sha256
    if digest is not None and not (isinstance(digest, str) and re.fullmatch(r"[0-9a-f]{64}", digest)):
        raise ManifestError(f"valid_brep_sha256 {digest!r} must be 64 lowercase hex digits (or absent)")
    if not _number(manifest.tolerance) or manifest.tolerance < 0:
        raise ManifestError(f"tolerance {manifest.tolerance!r} must be a finite number >= 0")
    sizes = manifest.sizes
    for name in ("target_size", "min_size", "max_size"):
        value = getattr(sizes, name)
        if not _number(value) or value <= 0:
            raise ManifestError(f"sizes: {name} {value!r} must be a positive finite number")
    if not _count(sizes.elements_across_web):
        raise ManifestError(f"sizes: elements_across_web {sizes.elements_across_web!r} must be a whole number >= 1")
    n_edges, n_vertices = len(manifest.edges), len(manifest.vertices)
    for f in manifest.faces:
        for name in ("thickness", "target_size"):
            value = getattr(f, name)
            if not _number(value) or value <= 0:
                raise ManifestError(f"face {f.index}: {name} {value!r} must be a positive finite number")
        if not _number(f.area) or f.area < 0:
            raise ManifestError(f"face {f.index}: area {f.area!r} must be a finite number >= 0")
        if not _point(f.centroid):
            raise ManifestError(f"face {f.index}: centroid {f.centroid!r} must be 3 finite numbers")
        if not isinstance(f.order, int) or isinstance(f.order, bool):
            raise ManifestError(f"face {f.index}: order {f.order!r} must be a whole number")
        if f.web is not None and not (isinstance(f.web.web, int) and _count(f.web.strip) and _count(f.web.of)):
            raise ManifestError(f"face {f.index}: web {f.web!r} must name a web and a strip k of n (k, n >= 1)")
        if f.role not in FACE_ROLES:
            raise ManifestError(f"face {f.index}: role {f.role!r} is not one of {', '.join(FACE_ROLES)}")
        _check_sources(f"face {f.index}", f.sources)
        for name, refs, limit in (("embedded_edges", f.embedded_edges, n_edges),
                                  ("embedded_vertices", f.embedded_vertices, n_vertices)):
            for ref in refs:
                if not _count(ref) or ref > limit:
                    raise ManifestError(f"face {f.index}: {name} names {ref!r}, which is not an index 1..{limit}")
    if manifest.step is not None:
        check_geometry_name(manifest.step.file)
        for position, f in enumerate(manifest.step.faces, start=1):
            if not 1 <= f.face <= len(manifest.faces):
                raise ManifestError(f"step face {position} ({f.name!r}): face {f.face} is not an index "
                                    f"1..{len(manifest.faces)}")
    for e in manifest.edges:
        if not _number(e.length) or e.length < 0:
            raise ManifestError(f"edge {e.index}: length {e.length!r} must be a finite number >= 0")
        if not _point(e.midpoint):
            raise ManifestError(f"edge {e.index}: midpoint {e.midpoint!r} must be 3 finite numbers")
        if e.rod is not None and (not isinstance(e.rod, int) or isinstance(e.rod, bool)):
            raise ManifestError(f"edge {e.index}: rod {e.rod!r} must be a rod id (a whole number) or null")
        if e.divisions is not None and not _count(e.divisions):
            raise ManifestError(f"edge {e.index}: divisions {e.divisions!r} must be a whole number >= 1")
        for role in e.roles:
            if role not in EDGE_ROLES:
                raise ManifestError(f"edge {e.index}: role {role!r} is not one of {', '.join(EDGE_ROLES)}")
        _check_sources(f"edge {e.index}", e.sources)
    for v in manifest.vertices:
        if not _point(v.xyz):
            raise ManifestError(f"vertex {v.index}: xyz {v.xyz!r} must be 3 finite numbers")
        for role in v.roles:
            if role not in VERTEX_ROLES:
                raise ManifestError(f"vertex {v.index}: role {role!r} is not one of {', '.join(VERTEX_ROLES)}")
        _check_sources(f"vertex {v.index}", v.sources)
    check_deck_values(manifest)


def check_deck_values(manifest: Manifest) -> None:
    """The materials, plates and rods the decks read (all optional)."""
    names = {STEEL.name}
    for m in manifest.materials:
        where = f"material {m.name!r}"
        if not isinstance(m.name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_.-]{0,63}", m.name):
            raise ManifestError(f"{where}: name must start with a letter (letters, digits, _ . -, at most 64)")
        for name in ("E", "rho"):
            value = getattr(m, name)
            if not _number(value) or value <= 0:
                raise ManifestError(f"{where}: {name} {value!r} must be a positive finite number")
        if not _number(m.nu) or not -1.0 < m.nu < 0.5:
            raise ManifestError(f"{where}: nu {m.nu!r} must be a number in (-1, 0.5)")
        if m.yield_stress is not None and (not _number(m.yield_stress) or m.yield_stress <= 0):
            raise ManifestError(f"{where}: yield_stress {m.yield_stress!r} must be a positive finite number")
        names.add(m.name)
    for kind, items in (("plate", manifest.plates), ("rod", manifest.rods)):
        for e in items:
            where = f"{kind} {e.id}"
            if not isinstance(e.id, int) or isinstance(e.id, bool):
                raise ManifestError(f"{where}: id must be a whole number")
            if e.material not in names:
                raise ManifestError(f"{where}: material {e.material!r} is not one of the manifest's materials")
            for name in ("normal",) if kind == "plate" else ("side", "flange"):
                value = getattr(e, name)
                if value is not None and (not _point(value) or not any(value)):
                    raise ManifestError(f"{where}: {name} {value!r} must be 3 finite numbers, not all 0, or null")
            for name in ("corners",) if kind == "plate" else ("points",):
                if not all(_point(p) for p in getattr(e, name)):
                    raise ManifestError(f"{where}: {name} must be a list of 3 finite numbers each")
            if kind == "rod":
                problem = profile_problem(e.profile)
                if problem:
                    raise ManifestError(f"{where}: profile {problem}")


def _check_sources(where: str, sources: list[Source]) -> None:
    for s in sources:
        if s.kind not in SOURCE_KINDS:
            raise ManifestError(f"{where}: source kind {s.kind!r} is not one of {', '.join(SOURCE_KINDS)}")


def read(path: str | Path) -> Manifest:
    """manifest.json read, with the cycle collector held off: the file's dicts and the
    entries made of them hold no cycles, and its passes over the millions of objects made
    were half the time (30 x 30 grid: 2.9 -> 1.4 s CPU)."""
    path = Path(path)
    with collector_paused():
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise ManifestError(f"{path}: no such manifest") from None
        except (OSError, ValueError) as exc:
            raise ManifestError(f"{path}: cannot read manifest: {exc}") from None
        except RecursionError:
            raise ManifestError(f"{path}: cannot read manifest: nested too deeply") from None
        return from_dict(data)


_ENTITY_LISTS = (("faces", FaceEntry), ("edges", EdgeEntry), ("vertices", VertexEntry))


def _manifest_from_rows(state: dict, rows: dict) -> Manifest:
    manifest = Manifest.__new__(Manifest)
    manifest.__dict__.update(state)
    for name, kind in _ENTITY_LISTS:
        setattr(manifest, name, list(itertools.starmap(kind, rows[name])))
    return manifest


def to_pickle(manifest: Manifest) -> bytes:
    """The manifest pickled, with the cycle collector held off: pickling makes a tuple per
    entity, and the collector's passes over them were a third of the time (30 x 30 grid:
    1.9-2.3 -> 1.2 s CPU)."""
    with collector_paused():
        return pickle.dumps(manifest, protocol=pickle.HIGHEST_PROTOCOL)


def from_pickle(data: bytes) -> Manifest:
    """The manifest `to_pickle` gave `data` for."""
    with collector_paused():
        return pickle.loads(data)


class PickledManifest:
    """A manifest as the bytes it was received as, standing for it where it is pickled
    again (the meshing process's job): what unpickles is the manifest itself."""

    __slots__ = ("data",)

    def __init__(self, data: bytes):
        self.data = data

    def __reduce__(self):
        return from_pickle, (self.data,)


@dataclass(frozen=True)
class ManifestSummary:
    """What a process that only passes a manifest on needs of it before reading it
    whole: its names and what the element budget counts (`budget.estimate_elements`)."""

    model: str
    geometry: str
    target_size: float | None
    """`sizes.target_size`."""
    face_sizes: tuple[tuple[float, float | None], ...]
    """(area, target_size) of each face, in face order."""


def summary(manifest: Manifest) -> ManifestSummary:
    return ManifestSummary(manifest.model, manifest.geometry, manifest.sizes.target_size,
                           tuple((f.area, f.target_size) for f in manifest.faces))


class ReceivedManifest:
    """A manifest received pickled from another process and left so until `load()`: the
    command's, from the repair child, goes on as the same bytes to the meshing process
    (`for_job`) and is read here only once the mesh has come back (the 30 x 30 grid's
    is 220 MB of objects, which this process held through the mesher's peak). Until
    then it answers `model`, `geometry` and the budget from its `summary`."""

    def __init__(self, data: bytes, summary: ManifestSummary):
        self._data: bytes | None = data
        self._manifest: Manifest | None = None
        self.summary = summary

    @property
    def model(self) -> str:
        return self.summary.model

    @property
    def geometry(self) -> str:
        return self.summary.geometry

    def load(self) -> Manifest:
        """The manifest itself, unpickled the first time (then the bytes are let go)."""
        if self._manifest is None:
            import gc

            self._manifest = from_pickle(self._data)
            self._data = None
            if gc.get_freeze_count():  # a process that keeps its heap out of the collector's scans
                gc.freeze()            # (`resources.freeze_long_lived`): the manifest with it
        return self._manifest


def loaded(manifest: "Manifest | ReceivedManifest") -> Manifest:
    """The manifest itself, whether it came as one or as a `ReceivedManifest`."""
    return manifest.load() if isinstance(manifest, ReceivedManifest) else manifest


def for_job(manifest: "Manifest | ReceivedManifest") -> "Manifest | PickledManifest":
    """What a job for another process carries of `manifest`: the bytes it was received as,
    where it is a `ReceivedManifest` not read yet (which keeps them for its own reading
    later), else the manifest, pickled with the job. On the 30 x 30 grid the command
    pickled the repair child's manifest again for the meshing process: 1.2 s on its
    path to the mesh."""
    if isinstance(manifest, ReceivedManifest):
        return manifest.load() if manifest._data is None else PickledManifest(manifest._data)
    return manifest
