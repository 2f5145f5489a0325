"""Reader and writer of our own schema (docs/schema.md, shipcad/schema/shipcad.schema.json)."""
from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

from ..errors import InputError
from ..model import (
    DEFAULT_TOLERANCE,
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
                 "response_points": "response point"}

# checks the reader and `validate` make themselves, with messages that name the point or size
SEMANTIC_VALIDATORS = {"uniqueItems", "anyOf", "allOf", "oneOf", "if", "then", "const"}


def _schema_error_message(error, data: dict) -> str:
    path = list(error.absolute_path)
    entity = "top level"
    rest = path
    if len(path) >= 2 and path[0] in SECTION_NAMES and isinstance(path[1], int):
        item = data[path[0]][path[1]]
        ident = item.get("id") if isinstance(item, dict) else None
        entity = f"{SECTION_NAMES[path[0]]} {ident}" if isinstance(ident, int) else f"{SECTION_NAMES[path[0]]} #{path[1] + 1}"
        rest = path[2:]
    elif path:
        entity, rest = str(path[0]), path[1:]
    field = "/".join(str(p) for p in rest)
    message = error.message if len(error.message) <= 120 else error.message[:117] + "..."
    return f"{entity}: {field + ': ' if field else ''}{message}"


def _validate_schema(data: dict) -> None:
    import jsonschema

    validator = jsonschema.Draft202012Validator(json_schema())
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
        )
    rods = {
        ident: Rod(ident, _pair(item, f"rod {ident}"), item.get("kind", "stiffener"))
        for ident, item in _unique(data.get("rods", []), "rod").items()
    }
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
    )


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
        if p.openings:
            out["openings"] = [opening(o) for o in p.openings]
        return out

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
        "points": [{"id": p.id, "xyz": list(p.xyz)} for _, p in sorted(model.points.items())],
        "plates": [plate(p) for _, p in sorted(model.plates.items())],
        "rods": [{"id": r.id, "points": list(r.points), "kind": r.kind} for _, r in sorted(model.rods.items())],
        "lines": [{"id": l.id, "points": list(l.points)} for _, l in sorted(model.lines.items())],
        "response_points": [{"id": r.id, "xyz": list(r.xyz)} for _, r in sorted(model.response_points.items())],
    }
