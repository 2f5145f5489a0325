"""Readers: a registry of input formats, detected from the content."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from ..errors import InputError
from ..model import Model
from . import legacy, native
from ._document import parse_json, parse_yaml

READERS: dict[str, tuple[Callable[[object], bool], Callable[..., Model]]] = {
    "shipcad": (native.looks_native, native.from_dict),
    "pyremakemsh": (legacy.looks_legacy, legacy.from_dict),
}


def load_document(path: str | Path) -> object:
    """Parse a JSON or YAML file; every failure is an InputError naming the file."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", str(path))
    if path.is_dir():
        raise InputError("is a folder, not an input file", str(path))
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", str(path)) from None
    try:
        if path.suffix.lower() in (".yaml", ".yml"):
            return parse_yaml(text)
        return parse_json(text)
    except InputError as exc:
        raise InputError(str(exc), str(path)) from None


def detect(data: object) -> str:
    for name, (looks, _) in READERS.items():
        if looks(data):
            return name
    if not isinstance(data, dict):
        raise InputError(f"expected an object at the top level, got {type(data).__name__}", "top level")
    raise InputError(
        "neither a shipcad document (\"format\": \"shipcad\") nor a legacy pyREMAKEmsh dictionary "
        "(sections 'Points' and 'Surfaces')",
        "top level",
    )


def from_data(data: object, name: str = "model") -> Model:
    fmt = detect(data)
    return READERS[fmt][1](data, name=name)


def read(path: str | Path) -> Model:
    """Read any supported input file into a Model (not yet validated)."""
    path = Path(path)
    data = load_document(path)
    try:
        return from_data(data, name=path.stem)
    except InputError as exc:
        raise InputError(str(exc), None) from None
