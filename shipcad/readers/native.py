"""Reader and writer of our own schema (docs/schema.md, shipcad/schema/shipcad.schema.json)."""
from __future__ import annotations

import json
import re
from functools import lru_cache
from importlib import resources
from typing import Any

from ..errors import InputError
from ..model import (
    DEFAULT_PROFILE,
    DEFAULT_TOLERANCE,
    STEEL,
    Material,
    Profile,
    ImprintLine,
    MeshHints,
    Model,
    Opening,
    Plate,
    Point,
    ResponsePoint,
    Rod,
    shape_of,
)
from mesher.sections import profile_problem
from ._checks import as_id_list, as_int_id, as_mapping, as_number, as_xyz

FORMAT = "shipcad"
VERSION = 1


def looks_native(data: Any) -> bool:
    return isinstance(data, dict) and data.get("format") == FORMAT


@lru_cache(maxsize=1)
def json_schema() -> dict:
    text = resources.files("shipcad").joinpath("schema/shipcad.schema.json").read_text()
    return json.loads(text)


SECTION_NAMES = {"points": "point", "plates": "plate", "rods": "rod", "lines": "line",
                 "response_points": "response point", "materials": "material"}

# checks the reader and `validate` make themselves, with messages that name the point or size
SEMANTIC_VALIDATORS = {"uniqueItems", "anyOf", "allOf", "oneOf", "if", "then", "const"}


def _schema_error_message(error, data: dict) -> str:
    path = list(error.absolute_path)
    entity = "top level"
    rest = path
    if len(path) >= 2 and path[0] in SECTION_NAMES and isinstance(path[1], int):
        item = data[path[0]][path[1]]
        key, kind = ("name", str) if path[0] == "materials" else ("id", int)
        ident = item.get(key) if isinstance(item, dict) else None
        entity = f"{SECTION_NAMES[path[0]]} {ident}" if isinstance(ident, kind) and not isinstance(ident, bool) \
            else f"{SECTION_NAMES[path[0]]} #{path[1] + 1}"
        rest = path[2:]
    elif path:
        entity, rest = str(path[0]), path[1:]
    field = "/".join(str(p) for p in rest)
    message = error.message if len(error.message) <= 120 else error.message[:117] + "..."
    return f"{entity}: {field + ': ' if field else ''}{message}"


ANNOTATIONS = {"description", "default", "title", "examples", "$comment"}


@lru_cache(maxsize=1)
def inlined_schema() -> dict:
    """`json_schema()` with every "#/$defs/NAME" reference replaced by its definition (a
    reference beside annotations only merged into it, beside other keywords under an
    allOf): the same errors from the same keywords at the same places, without the
    validator's look-up of a reference for every point and plate (30 x 30 grid: 1.12 ->
    0.77 s). The schema as written where it has any other kind of reference or a cycle."""
    schema = json_schema()
    definitions = schema.get("$defs", {})

    def inline(node, seen: tuple):
        if isinstance(node, list):
            return [inline(item, seen) for item in node]
        if not isinstance(node, dict):
            return node
        out = {key: inline(value, seen) for key, value in node.items() if key not in ("$ref", "$defs")}
        ref = node.get("$ref")
        if ref is None:
            return out
        name = ref[len("#/$defs/"):] if isinstance(ref, str) and ref.startswith("#/$defs/") else None
        if name not in definitions or name in seen:
            raise LookupError(ref)
        target = inline(definitions[name], seen + (name,))
        if set(out) <= ANNOTATIONS and isinstance(target, dict):
            return {**target, **out}
        return {**out, "allOf": out.get("allOf", []) + [target]}

    try:
        return {**inline(schema, ()), "$schema": schema.get("$schema")}
    except LookupError:
        return schema


def _validate_schema(data: dict) -> None:
    import jsonschema

    validator = jsonschema.Draft202012Validator(inlined_schema())
    errors = sorted(validator.iter_errors(data), key=lambda e: (list(map(str, e.absolute_path)), e.message))
    errors = [e for e in errors if e.validator not in SEMANTIC_VALIDATORS]
    if errors:
        raise InputError(_schema_error_message(errors[0], data))


def _unique(section: list, kind: str) -> dict[int, dict]:
    out: dict[int, dict] = {}
    if not isinstance(section, list):
        raise InputError(f"section '{kind}s' must be a list")
    for position, item in enumerate(section, start=1):
        item = as_mapping(item, f"{kind} #{position}")
        if "id" not in item:
            raise InputError("missing field 'id'", f"{kind} #{position}")
        ident = as_int_id(item["id"], f"{kind} #{position}")
        if ident in out:
            raise InputError(f"duplicate id {ident}", f"{kind} {ident}")
        out[ident] = item
    return out


def _opening(raw: Any, entity: str) -> Opening:
    raw = as_mapping(raw, entity)
    for key in ("x", "y"):
        if key not in raw:
            raise InputError(f"missing field '{key}'", entity)
    values = {
        key: as_number(raw.get(key, 0.0), entity, key, non_negative=key in "abr")
        for key in ("x", "y", "phi", "a", "b", "r")
    }
    opening = Opening(**values)
    if opening.a == 0 and opening.b == 0 and opening.r == 0:
        raise InputError("all sizes (a, b, r) are zero", entity)
    if opening.r == 0 and (opening.a == 0 or opening.b == 0):
        raise InputError("a rectangle (r = 0) needs a > 0 and b > 0", entity)
    declared = raw.get("shape")
    if declared is not None and declared != shape_of(opening.a, opening.b, opening.r):
        raise InputError(
            f"shape '{declared}' does not agree with a={opening.a:g}, b={opening.b:g}, r={opening.r:g} "
            f"(that is a {shape_of(opening.a, opening.b, opening.r)})",
            entity,
        )
    return opening


def from_dict(data: dict, name: str = "model") -> Model:
    if data.get("version") != VERSION:
        raise InputError(f"version {data.get('version')!r} is not supported (expected {VERSION})", "top level")
    _validate_schema(data)
    points = {
        ident: Point(ident, as_xyz(item.get("xyz"), f"point {ident}"))
        for ident, item in _unique(data["points"], "point").items()
    }
    materials = _materials(data.get("materials", []))
    plates = {}
    for ident, item in _unique(data["plates"], "plate").items():
        entity = f"plate {ident}"
        thickness = item.get("thickness")
        if thickness is not None:
            thickness = as_number(thickness, entity, "thickness", positive=True)
        openings = tuple(
            _opening(raw, f"{entity} opening {k}") for k, raw in enumerate(item.get("openings", []), start=1)
        )
        plates[ident] = Plate(
            id=ident,
            corners=as_id_list(item.get("corners"), entity, "corners"),
            kind=item.get("kind", "regular"),
            thickness=thickness,
            openings=openings,
            material=_material_name(item, entity, materials),
            normal=_direction(item, entity, "normal"),
        )
    rods = {}
    for ident, item in _unique(data.get("rods", []), "rod").items():
        entity = f"rod {ident}"
        rods[ident] = Rod(ident, _pair(item, entity), item.get("kind", "stiffener"),
                          profile=_profile(item, entity), material=_material_name(item, entity, materials),
                          side=_direction(item, entity, "side"), flange=_direction(item, entity, "flange"))
    lines = {
        ident: ImprintLine(ident, _pair(item, f"line {ident}"))
        for ident, item in _unique(data.get("lines", []), "line").items()
    }
    response_points = {
        ident: ResponsePoint(ident, as_xyz(item.get("xyz"), f"response point {ident}"))
        for ident, item in _unique(data.get("response_points", []), "response point").items()
    }
    mesh = data.get("mesh", {})
    hints = MeshHints(
        target_size=_optional_size(mesh, "target_size"),
        min_size=_optional_size(mesh, "min_size"),
        max_size=_optional_size(mesh, "max_size"),
        elements_across_web=int(mesh.get("elements_across_web", 4)),
    )
    tolerance = as_number(data.get("tolerance", DEFAULT_TOLERANCE), "top level", "tolerance", positive=True)
    return Model(
        points=points,
        plates=plates,
        rods=rods,
        lines=lines,
        response_points=response_points,
        hints=hints,
        units=data.get("units", "mm"),
        tolerance=tolerance,
        name=str(data.get("name", name)),
        materials=materials,
    )


def _materials(section: Any) -> dict[str, Material]:
    out = {STEEL.name: STEEL}
    if not isinstance(section, list):
        raise InputError("section 'materials' must be a list", "top level")
    given: set[str] = set()
    for position, raw in enumerate(section, start=1):
        raw = as_mapping(raw, f"material #{position}")
        name = raw.get("name")
        if not isinstance(name, str) or not name:
            raise InputError("missing field 'name'", f"material #{position}")
        entity = f"material {name}"
        if name in given:
            raise InputError(f"name {name!r} is defined twice", entity)
        deck_name = re.sub(r"[^A-Za-z0-9_]", "_", name).upper()
        twin = next((other for other in given if re.sub(r"[^A-Za-z0-9_]", "_", other).upper() == deck_name), None)
        if twin is not None:
            raise InputError(f"name {name!r} is written {deck_name} in the decks, as {twin!r} is", entity)
        given.add(name)
        values = {key: as_number(raw.get(key), entity, key) for key in ("E", "nu", "rho")}
        if values["E"] <= 0 or values["rho"] <= 0:
            bad = "E" if values["E"] <= 0 else "rho"
            raise InputError(f"{bad} {values[bad]:g} must be positive", entity)
        if not -1.0 < values["nu"] < 0.5:
            raise InputError(f"nu {values['nu']:g} must lie between -1 and 0.5", entity)
        yield_stress = raw.get("yield_stress")
        if yield_stress is not None:
            yield_stress = as_number(yield_stress, entity, "yield_stress", positive=True)
        out[name] = Material(name, values["E"], values["nu"], values["rho"], yield_stress)
    return out


def _material_name(item: dict, entity: str, materials: dict[str, Material]) -> str:
    name = item.get("material", STEEL.name)
    if name not in materials:
        raise InputError(f"material: {name!r} is not defined (defined: {', '.join(sorted(materials))})", entity)
    return name


def _direction(item: dict, entity: str, field: str) -> tuple[float, float, float] | None:
    if item.get(field) is None:
        return None
    xyz = as_xyz(item[field], entity, field)
    if not any(xyz):
        raise InputError(f"{field}: [0, 0, 0] gives no direction", entity)
    return xyz


def _profile(item: dict, entity: str) -> Profile:
    raw = item.get("profile")
    if raw is None:
        return DEFAULT_PROFILE
    raw = as_mapping(raw, entity)
    shape = raw.get("shape")
    flanged = shape in ("tee", "angle")
    for key in ("bf", "tf"):
        if not flanged and key in raw:
            raise InputError(f"profile/{key}: a {shape} profile has no flange dimension {key}", entity)
        if flanged and key not in raw:
            raise InputError(f"profile/{key}: a {shape} profile needs its flange dimension {key}", entity)
    sizes = {key: as_number(raw.get(key, 0.0), entity, f"profile/{key}") for key in ("h", "tw", "bf", "tf")}
    profile = Profile(str(shape), **sizes)
    problem = profile_problem(profile)
    if problem:
        raise InputError(f"profile/{problem}", entity)
    return profile


def _pair(item: dict, entity: str) -> tuple[int, int]:
    ids = as_id_list(item.get("points"), entity, "points")
    if len(ids) != 2:
        raise InputError(f"points must name exactly 2 point ids, got {len(ids)}", entity)
    return (ids[0], ids[1])


def _optional_size(mesh: dict, key: str) -> float | None:
    if mesh.get(key) is None:
        return None
    return as_number(mesh[key], "mesh", key, positive=True)


def to_dict(model: Model) -> dict:
    """The model in the native schema (used by `shipcad convert`)."""

    def opening(o: Opening) -> dict:
        return {"shape": o.shape, "x": o.x, "y": o.y, "phi": o.phi, "a": o.a, "b": o.b, "r": o.r}

    def plate(p: Plate) -> dict:
        out: dict[str, Any] = {"id": p.id, "corners": list(p.corners), "kind": p.kind}
        if p.thickness is not None:
            out["thickness"] = p.thickness
        if p.material != STEEL.name:
            out["material"] = p.material
        if p.normal is not None:
            out["normal"] = list(p.normal)
        if p.openings:
            out["openings"] = [opening(o) for o in p.openings]
        return out

    def rod(r: Rod) -> dict:
        out: dict[str, Any] = {"id": r.id, "points": list(r.points), "kind": r.kind}
        if r.profile != DEFAULT_PROFILE:
            p = r.profile
            out["profile"] = {"shape": p.shape, "h": p.h, "tw": p.tw}
            if p.shape in ("tee", "angle"):
                out["profile"].update(bf=p.bf, tf=p.tf)
        if r.material != STEEL.name:
            out["material"] = r.material
        for key in ("side", "flange"):
            if getattr(r, key) is not None:
                out[key] = list(getattr(r, key))
        return out

    materials = [
        {"name": m.name, "E": m.E, "nu": m.nu, "rho": m.rho}
        | ({} if m.yield_stress is None else {"yield_stress": m.yield_stress})
        for name, m in sorted(model.materials.items()) if m != STEEL
    ]

    hints = {
        key: value
        for key, value in (
            ("target_size", model.hints.target_size),
            ("min_size", model.hints.min_size),
            ("max_size", model.hints.max_size),
            ("elements_across_web", model.hints.elements_across_web),
        )
        if value is not None
    }
    return {
        "format": FORMAT,
        "version": VERSION,
        "name": model.name,
        "units": model.units,
        "tolerance": model.tolerance,
        "mesh": hints,
        **({"materials": materials} if materials else {}),
        "points": [{"id": p.id, "xyz": list(p.xyz)} for _, p in sorted(model.points.items())],
        "plates": [plate(p) for _, p in sorted(model.plates.items())],
        "rods": [rod(r) for _, r in sorted(model.rods.items())],
        "lines": [{"id": l.id, "points": list(l.points)} for _, l in sorted(model.lines.items())],
        "response_points": [{"id": r.id, "xyz": list(r.xyz)} for _, r in sorted(model.response_points.items())],
    }
