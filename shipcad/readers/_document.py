"""Parsing JSON and YAML documents defensively.

A hostile or broken input file must give a one-line InputError, never a
RecursionError, a ValueError from Python's int conversion limit, an alias bomb or
a string that cannot be written later. What is refused here:

- nesting deeper than `MAX_DEPTH` (checked before the JSON parser recurses, and
  while composing YAML);
- a number literal longer than `MAX_NUMBER_CHARS` characters;
- a key given twice in one object / mapping (the second would silently replace
  the first: a second ``"rods": []`` drops a section);
- YAML aliases (``*name``): their expansion is unbounded (billion laughs);
- text that cannot be encoded as UTF-8 (lone surrogates such as ``"\\ud800"``) or that
  holds control characters (line breaks, terminal escapes).
"""
from __future__ import annotations

import json
import re
from typing import Any

import numpy as np

from ..errors import InputError

MAX_DEPTH = 64
"""Deepest nesting of objects/lists accepted; our schemas need 5."""

MAX_NUMBER_CHARS = 100
"""Longest number literal accepted (a float64 needs at most 24 characters)."""

_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


class _AbsurdNumber:
    """Stands for a number literal too long to convert; the document check refuses it
    with the place where it occurs."""

    __slots__ = ("text",)

    def __init__(self, text: str):
        self.text = text


class _RepeatedKey(dict):
    """An object in which a key occurs twice; the document check refuses it."""

    __slots__ = ("repeated",)


def _json_object_hook(repeats: list):
    def make_object(pairs: list[tuple[str, Any]]) -> dict:
        obj = dict(pairs)
        if len(obj) == len(pairs):
            return obj
        seen: set[str] = set()
        marked = _RepeatedKey(obj)
        marked.repeated = next(k for k, _ in pairs if k in seen or seen.add(k))
        repeats.append(marked)
        return marked

    return make_object


def _json_int(text: str) -> int | _AbsurdNumber:
    return _AbsurdNumber(text) if len(text) > MAX_NUMBER_CHARS else int(text)


def _json_float(text: str) -> float | _AbsurdNumber:
    return _AbsurdNumber(text) if len(text) > MAX_NUMBER_CHARS else float(text)


def _table(chars: str, value: int = 1) -> np.ndarray:
    table = np.zeros(256, dtype=np.int8)
    table[[ord(c) for c in chars]] = value
    return table


_BRACKET_STEP = _table("[{") - _table("]}")
_NUMBER_CHAR = _table("0123456789+-.eE").astype(bool)
# escapes that make a lone surrogate or a control character (raw ones are invalid JSON)
_SUSPICIOUS_ESCAPE = re.compile(r"\\u[dD][89a-fA-F]|\\[bfnrt]|\\u00[01]|\\u007[fF]|\x7f")


def _check_json_depth(raw: bytes) -> None:
    chars = np.frombuffer(raw, dtype=np.uint8)
    brackets = np.flatnonzero(_BRACKET_STEP[chars])
    if not len(brackets):
        return
    if b'\\"' in raw:  # escaped quotes: find the strings the slow way
        skeleton = _JSON_STRING.sub('""', raw.decode("utf-8")).encode("utf-8")
        return _check_depth_of_skeleton(skeleton)
    # a bracket is inside a string when an odd number of quotes precede it
    quotes = np.flatnonzero(chars == ord('"'))
    outside = np.searchsorted(quotes, brackets) % 2 == 0
    brackets = brackets[outside]
    depth = np.cumsum(_BRACKET_STEP[chars[brackets]], dtype=np.int64)
    if len(depth) and int(depth.max()) > MAX_DEPTH:
        where = int(brackets[int(np.argmax(depth > MAX_DEPTH))])
        _too_deep(raw.count(b"\n", 0, where) + 1)


def _check_depth_of_skeleton(skeleton: bytes) -> None:
    # JSON strings hold no raw line breaks, so line numbers survive blanking them
    depth = np.cumsum(_BRACKET_STEP[np.frombuffer(skeleton, dtype=np.uint8)], dtype=np.int64)
    if len(depth) and int(depth.max()) > MAX_DEPTH:
        _too_deep(skeleton.count(b"\n", 0, int(np.argmax(depth > MAX_DEPTH))) + 1)


def _too_deep(line: int):
    raise InputError(f"objects and lists nested more than {MAX_DEPTH} deep (at line {line})")


def _longest_number_like_run(raw: bytes) -> int:
    mask = np.concatenate(([False], _NUMBER_CHAR[np.frombuffer(raw, dtype=np.uint8)], [False]))
    edges = np.flatnonzero(mask[1:] != mask[:-1])
    return int((edges[1::2] - edges[0::2]).max()) if len(edges) else 0


def parse_json(text: str) -> Any:
    """The document in `text`; raises InputError (without the file name).

    The checks cost little on large files: nesting is measured with numpy on the
    bytes, and the document is walked (naming the place of a problem) only when
    the parser met a repeated key or the text holds a suspicious escape or a long
    run of number characters."""
    raw = text.encode("utf-8")
    _check_json_depth(raw)
    long_numbers = _longest_number_like_run(raw) > MAX_NUMBER_CHARS
    numbers = {"parse_int": _json_int, "parse_float": _json_float} if long_numbers else {}
    repeats: list = []
    try:
        # NaN and Infinity literals are read as floats: the readers refuse them naming entity and field
        data = json.loads(text, object_pairs_hook=_json_object_hook(repeats), **numbers)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:  # cannot happen below MAX_DEPTH; kept as a last guard
        raise InputError(f"objects and lists nested more than {MAX_DEPTH} deep") from None
    if repeats or long_numbers or _SUSPICIOUS_ESCAPE.search(text):
        check_document(data)
    return data


def parse_yaml(text: str) -> Any:
    """The document in `text` through a safe loader without aliases; raises InputError."""
    import yaml

    loader = _yaml_loader_class()(text)
    try:
        data = loader.get_single_data()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise InputError(f"not valid YAML{where}") from None
    except RecursionError:  # cannot happen below MAX_DEPTH; kept as a last guard
        raise InputError(f"mappings and lists nested more than {MAX_DEPTH} deep") from None
    finally:
        loader.dispose()
    check_document(data)
    return data


_YAML_LOADER = None


def _yaml_loader_class():
    global _YAML_LOADER
    if _YAML_LOADER is None:
        _YAML_LOADER = _make_yaml_loader()
    return _YAML_LOADER


def _make_yaml_loader():
    import yaml

    class BoundedSafeLoader(yaml.SafeLoader):
        """yaml.SafeLoader refusing aliases, deep nesting, repeated keys and absurd numbers."""

        depth = 0

        def compose_node(self, parent, index):
            event = self.peek_event()
            line = event.start_mark.line + 1
            if isinstance(event, yaml.AliasEvent):
                raise InputError(f"line {line}: YAML aliases (*{event.anchor}) are not accepted; write the value out")
            self.depth += 1
            try:
                if self.depth > MAX_DEPTH:
                    raise InputError(f"mappings and lists nested more than {MAX_DEPTH} deep (at line {line})")
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

        def construct_mapping(self, node, deep=False):
            mapping = super().construct_mapping(node, deep=deep)
            if len(mapping) < len(node.value):
                seen = set()  # the keys are hashable: the mapping was built from them
                for key_node, _ in node.value:
                    key = self.construct_object(key_node, deep=True)
                    if key in seen:
                        raise InputError(f"line {key_node.start_mark.line + 1}: key {_quoted(key)} is given twice")
                    seen.add(key)
            return mapping

        def construct_bounded_number(self, node):
            text = self.construct_scalar(node)
            if len(text) > MAX_NUMBER_CHARS:
                raise InputError(f"line {node.start_mark.line + 1}: {_absurd_number(text)}")
            if node.tag.endswith(":int"):
                return self.construct_yaml_int(node)
            return self.construct_yaml_float(node)

    BoundedSafeLoader.add_constructor("tag:yaml.org,2002:int", BoundedSafeLoader.construct_bounded_number)
    BoundedSafeLoader.add_constructor("tag:yaml.org,2002:float", BoundedSafeLoader.construct_bounded_number)
    return BoundedSafeLoader


# ----------------------------------------------------------------- document check
def check_document(data: Any) -> None:
    """Refuse repeated keys, absurd numbers and text that cannot be encoded,
    naming where they are (``plates[2].name``). Nesting is bounded by now."""
    stack: list[tuple[Any, str]] = [(data, "")]
    while stack:
        value, where = stack.pop()
        if isinstance(value, dict):
            if isinstance(value, _RepeatedKey):
                raise InputError(f"key {_quoted(value.repeated)} is given twice", where or "top level")
            for key, item in value.items():
                if isinstance(key, str):
                    _check_text(key, f"key {_where(where, key)}")
                stack.append((item, _where(where, key)))
        elif isinstance(value, list):
            stack.extend((item, f"{where}[{k}]") for k, item in enumerate(value))
        elif isinstance(value, str):
            _check_text(value, where or "top level")
        elif isinstance(value, _AbsurdNumber):
            raise InputError(_absurd_number(value.text), where or "top level")


_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def _check_text(text: str, where: str) -> None:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise InputError(
            f"text holds {text[exc.start]!r} at position {exc.start}, which is not a character "
            "(a lone UTF-16 surrogate); no output format can write it",
            where,
        ) from None
    control = _CONTROL.search(text)
    if control:
        # a line break or terminal escape in a name would break one-line messages and file headers
        raise InputError(f"text holds the control character {control.group()!r} at position {control.start()}", where)


def _where(parent: str, key: Any) -> str:
    key_text = str(key)
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key_text):
        return f"{parent}.{key_text}" if parent else key_text
    return f"{parent}[{_quoted(key)}]"


def _quoted(key: Any) -> str:
    text = json.dumps(key, ensure_ascii=True) if isinstance(key, str) else repr(key)
    return text if len(text) <= 40 else text[:37] + "..."


def _absurd_number(text: str) -> str:
    return f"a number written with {len(text)} characters ({text[:12]}...) is refused (at most {MAX_NUMBER_CHARS})"
