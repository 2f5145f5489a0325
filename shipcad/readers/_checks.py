"""Small typed accessors shared by the readers: each failure names entity and field."""
from __future__ import annotations

import math
import re
from typing import Any

from ..errors import InputError

ABSURD = 1e9
"""Coordinates beyond this (mm: a million kilometres... of a ship) are refused."""


MAX_ID = 99_999_999
"""Largest id accepted: 8 digits, what every export can write (a Nastran small-field
card holds 8 characters; Abaqus and gmsh ids are 32-bit)."""

_DECIMAL = re.compile(r"\s*-?[0-9]{1,100}\s*")


def as_int_id(value: Any, entity: str) -> int:
    if isinstance(value, bool):
        raise InputError(f"id {value!r} is not an integer", entity)
    if isinstance(value, int):
        result = value
    elif isinstance(value, str) and _DECIMAL.fullmatch(value):
        result = int(value)
    elif isinstance(value, float) and value.is_integer():
        result = int(value)
    else:
        raise InputError(f"id {_short(value)} is not an integer", entity)
    if result < 0:
        raise InputError(f"id {result} is negative", entity)
    if result > MAX_ID:
        raise InputError(f"id {_short(result)} is too large: ids are 0 .. {MAX_ID} (8 digits, as every export writes them)",
                         entity)
    return result


def as_number(value: Any, entity: str, field: str, *, positive: bool = False, non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{field} {value!r} is not a number", entity)
    x = float(value)
    if not math.isfinite(x):
        name = "NaN" if math.isnan(x) else ("Infinity" if x > 0 else "-Infinity")
        raise InputError(f"{field}: {name} is not a number this tool accepts (not finite)", entity)
    if abs(x) > ABSURD:
        raise InputError(f"{field} {x:g} is absurdly large", entity)
    if positive and x <= 0:
        raise InputError(f"{field} {x:g} must be positive", entity)
    if non_negative and x < 0:
        raise InputError(f"{field} {x:g} must not be negative", entity)
    return x


def as_xyz(value: Any, entity: str, field: str = "xyz") -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise InputError(f"{field} must be a list of 3 numbers, got {_short(value)}", entity)
    x, y, z = (as_number(c, entity, f"{field}[{i}]") for i, c in enumerate(value))
    return (x, y, z)


def as_id_list(value: Any, entity: str, field: str) -> tuple[int, ...]:
    if not isinstance(value, (list, tuple)):
        raise InputError(f"{field} must be a list of point ids, got {_short(value)}", entity)
    return tuple(as_int_id(v, f"{entity} {field}") for v in value)


def as_mapping(value: Any, entity: str) -> dict:
    if not isinstance(value, dict):
        raise InputError(f"must be an object, got {_short(value)}", entity)
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
