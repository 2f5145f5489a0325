"""Readers: a registry of input formats, detected from the content, and of the
document syntaxes they come in, chosen by the file's suffix.

- `PARSERS`: suffix -> parser of the text (JSON, YAML); `SUFFIXES` what a folder of
  models is searched for. Any other suffix is read as JSON.
- `READERS`: format name -> (looks like it?, reader): our own schema, the legacy
  pyREMAKEmsh dictionary.
- `DUMPERS`: suffix -> writer of a document in that syntax (`convert`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from ..errors import InputError
from ..model import Model
from . import legacy, native
from ._document import parse_json, parse_yaml

PARSERS: dict[str, Callable[[str], object]] = {".json": parse_json, ".yaml": parse_yaml, ".yml": parse_yaml}
SUFFIXES = tuple(PARSERS)


def _dump_json(data) -> str:
    import json

    return json.dumps(data, indent=1, sort_keys=False) + "\n"


def _dump_yaml(data) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)


DUMPERS: dict[str, Callable[[object], str]] = {".json": _dump_json, ".yaml": _dump_yaml, ".yml": _dump_yaml}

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
    parse = PARSERS.get(path.suffix.lower(), parse_json)
    try:
        return parse(text)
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
