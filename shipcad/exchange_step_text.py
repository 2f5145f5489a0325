"""The STEP file's open shells regrouped into manifold patches, and its faces coloured,
on the written text.

`cad_export.step_shells_as_patches` does the same on the transferred model, but every
shell it adds costs two calls that hand a STEP entity to OCCT as a `Standard_Transient`,
which pybind resolves in about 2 ms each (30 x 30 grid: 3,800 shells, 15 s). Here the
writer writes the shells it made (one per connected set of faces), and the file is
then rewritten: each surface model lists its shell and one new open shell per further
patch, each shell keeps its first patch's faces, and the new shells are appended after
the last entity, numbered on from it, as `AddEntity` would have put them. Records are
laid out as OCCT's writer lays them (`_record`), so the file is byte for byte the one
the model route writes.

The colours (`colour_records`) are appended in the same pass: one style per colour
and a styled item per face, in the shape representation's context, where OCCT's writer
puts the seven records of a style for every face.

The patches come from the BREP side (`exchange_shells.shell_patches`); before touching
the file, each surface model's shell is checked to hold exactly the faces expected, by
name and in order. Anything else (a surface model with several shells, a face missing)
answers False and the caller takes the model route.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

LINE_LIMIT = 72
"""OCCT's STEP writer starts a new line before a token that would pass this column."""

_KIND = re.compile(rb" = (OPEN_SHELL|SHELL_BASED_SURFACE_MODEL|ADVANCED_FACE|SHAPE_REPRESENTATION"
                   rb"|MANIFOLD_SURFACE_SHAPE_REPRESENTATION)\(")
"""A record's kind, found by what follows its number (a literal the search skips to fast;
`^#\\d+ = ...` in multi-line mode tries every byte: 6 times slower); `_NUMBER` then
checks that the line starts with the record's number."""
_NUMBER = re.compile(rb"#(\d+)")
_FACE_NAME = re.compile(rb"#\d+ = ADVANCED_FACE\('((?:[^'\n]|'')*)'")  # on the record's first line
_REFS = re.compile(rb"#(\d+)")


def _record(number: int, kind: str, refs: list[int], after: str = "") -> bytes:
    """`#N = KIND('',(#a,#b,...)AFTER);` wrapped the way OCCT's StepData_StepWriter wraps it:
    a token that would pass column 72 starts a new line, indented 4 inside the list and
    2 for the record's closing `);`. `after`: the record's parameters after the list
    (`,#ctx`), each a token of its own."""
    lines: list[str] = []
    line = f"#{number} = {kind}('',("

    def add(token: str, indent: str = "    ") -> None:
        nonlocal line
        if len(line) + len(token) > LINE_LIMIT:
            lines.append(line)
            line = indent + token
        else:
            line += token

    for k, ref in enumerate(refs):
        if k:
            add(",")
        add(f"#{ref}")
    add(")")
    for token in re.findall(r",[^,]+", after):
        add(token)
    add(");", "  ")
    lines.append(line)
    return ("\n".join(lines) + "\n").encode("ascii")


def _step_string(text: str) -> bytes | None:
    """A name as the STEP file spells it; None for what this reader does not decode."""
    try:
        return text.replace("\\", "\\\\").replace("'", "''").encode("ascii")
    except UnicodeEncodeError:
        return None


BLOCK = 1 << 18
"""Bytes read at a time: the file (30 x 30 grid: 70 MB) is never held whole (8 MB
blocks added 30 MB to the step's peak and were no faster)."""


def _blocks(path: Path):
    """(offset, bytes) of the file in blocks that end at a line's end (the last one at the file's)."""
    with open(path, "rb") as file:
        offset, carry = 0, b""
        while True:
            block = file.read(BLOCK)
            if not block:
                if carry:
                    yield offset, carry
                return
            block = carry + block
            cut = block.rfind(b"\n") + 1
            if cut == 0:
                carry = block
                continue
            yield offset, block[:cut]
            offset += cut
            carry = block[cut:]


def _line_start(block: bytes, line: bytes, position: int) -> int:
    """Where the first line `line` (with its newline) at or after `position` starts, -1 if none."""
    if block.startswith(line, position) and (position == 0 or block[position - 1:position] == b"\n"):
        return position
    found = block.find(b"\n" + line, position)
    return found + 1 if found >= 0 else -1


@dataclass
class _Scan:
    """What `_scan` finds in a written STEP file."""

    models: list[tuple[int, list[int]]]
    """Surface models: (number, shell refs)."""
    shells: dict[int, list[int]]
    """Open shells: number -> face refs."""
    names: dict[int, bytes]
    """Faces: number -> name (as spelt in the file)."""
    last: int
    """The last entity's number."""
    spans: dict[int, tuple[int, int]]
    """Where each shell and surface model record lies (start, end bytes)."""
    data_end: int | None
    """Where the data section's ENDSEC line starts."""
    contexts: list[int]
    """Each shape representation's context (its last reference)."""


def _scan(path: Path) -> _Scan:
    """The surface models, open shells, face names, last entity number, shape
    representations' contexts of a written STEP file, and where its records lie. Records are found with regular expressions a block at a time (a Python
    loop over every line, here and in `_rewrite`, was nearly all of the regrouping's
    0.55 s of CPU on the 15 x 15 grid; 0.14 s now)."""
    models: list[tuple[int, list[int]]] = []
    shells: dict[int, list[int]] = {}
    names: dict[int, bytes] = {}
    spans: dict[int, tuple[int, int]] = {}
    contexts: list[int] = []
    last = 0
    data_end = None
    in_data = False
    pending = b""  # a record running past its block, from its line's start on
    pending_at = 0
    for offset, block in _blocks(path):
        if pending:
            block, offset = pending + block, pending_at
            pending = b""
        position = 0
        if not in_data:
            found = _line_start(block, b"DATA;\n", 0)
            if found < 0:
                continue
            in_data, position = True, found + len(b"DATA;\n")
        for found in _KIND.finditer(block, position):
            start = block.rfind(b"\n", 0, found.start()) + 1
            head = _NUMBER.fullmatch(block, start, found.start())
            if head is None:
                continue  # not at a record's start
            number, kind = int(head.group(1)), found.group(1)
            if kind == b"ADVANCED_FACE":
                name = _FACE_NAME.match(block, start)
                if name is not None:
                    names[number] = name.group(1)
                continue
            end = block.find(b";\n", found.end())
            if end < 0:
                pending, pending_at = block[start:], offset + start
                break
            refs = [int(r) for r in _REFS.findall(block, found.end(), end)]
            if kind.endswith(b"SHAPE_REPRESENTATION"):  # the shape's (one shell-based model: a manifold one)
                contexts.append(refs[-1] if refs else 0)
                continue
            if kind == b"OPEN_SHELL":
                shells[number] = refs
            else:
                models.append((number, refs))
            spans[number] = (offset + start, offset + end + 2)
        if pending:
            block = block[:len(block) - len(pending)]
        entity = block.rfind(b"\n#")
        if entity >= 0 or block.startswith(b"#"):
            start = entity + 1
            last = int(block[start + 1:block.index(b" ", start)])
        if data_end is None:
            found = _line_start(block, b"ENDSEC;\n", position)
            if found >= 0:
                data_end = offset + found
    return _Scan(models, shells, names, last, spans, data_end, contexts)


def regroup_shells(path: Path, out: Path, patches: list[list[list[int]]], names: list[list[str]],
                   colours: dict[str, tuple[float, float, float]] | None = None) -> bool:
    """Write `path` to `out` with every surface model's open shell split into its manifold
    patches: `patches[s]` the patches (face positions in the shell) of the s-th surface
    model's shell, `names[s]` the names of that shell's faces in order; with `colours`
    (face name -> colour), the faces coloured too (`colour_records`, after the new
    shells). False (and `out` untouched) when the file is not laid out as expected."""
    found = _scan(path)
    models, shells, face_names, last, spans, data_end = (found.models, found.shells, found.names, found.last,
                                                         found.spans, found.data_end)
    if data_end is None:
        return False
    if len(models) != len(patches) or len(names) != len(patches):
        return False
    replace: dict[int, bytes] = {}
    appended: list[bytes] = []
    number = last
    for (model, refs), shell_patches, shell_names in zip(models, patches, names):
        if len(refs) != 1 or refs[0] not in shells:
            return False
        faces = shells[refs[0]]
        expected = [_step_string(n) for n in shell_names]
        if len(faces) != len(expected) or any(face_names.get(f) != e for f, e in zip(faces, expected)):
            return False
        if sorted(k for patch in shell_patches for k in patch) != list(range(len(faces))):
            return False
        if len(shell_patches) == 1:
            continue
        boundary = [refs[0]]
        for patch in shell_patches[1:]:
            number += 1
            boundary.append(number)
            appended.append(_record(number, "OPEN_SHELL", [faces[k] for k in patch]))
        replace[refs[0]] = _record(refs[0], "OPEN_SHELL", [faces[k] for k in shell_patches[0]])
        replace[model] = _record(model, "SHELL_BASED_SURFACE_MODEL", boundary)
    if colours is not None:
        styled = _styles_of(found, colours)
        if styled is None:
            return False
        appended.append(colour_records(number + 1, *styled))
    _rewrite(path, out, sorted((spans[n], text) for n, text in replace.items()), data_end, appended)
    return True


def colour_faces(path: Path, out: Path, colours: dict[str, tuple[float, float, float]]) -> bool:
    """Write `path` to `out` with its faces coloured (`colours`: face name -> colour), the
    records appended after the last entity (`colour_records`). False (and `out` untouched)
    when the file is not laid out as expected: every face named in `colours`, one shape
    representation."""
    found = _scan(path)
    styled = _styles_of(found, colours)
    if found.data_end is None or styled is None:
        return False
    _rewrite(path, out, [], found.data_end, [colour_records(found.last + 1, *styled)])
    return True


def _styles_of(found: _Scan, colours: dict[str, tuple[float, float, float]]):
    """(faces [numbers, in file order], their colours, the shape representation's context)
    for `colour_records`, or None where a face of `colours` is not in the file, or the
    file has other than one shape representation."""
    if len(found.contexts) != 1 or not found.contexts[0]:
        return None
    wanted = {_step_string(name): colour for name, colour in colours.items()}
    faces = sorted(number for number, name in found.names.items() if name in wanted)
    if len(faces) != len(wanted):
        return None
    return faces, [wanted[found.names[f]] for f in faces], found.contexts[0]


def _real(value: float) -> str:
    """A STEP real as OCCT's writer spells it (12 significant digits, a point always)."""
    text = f"{value:.12G}"
    mantissa, e, exponent = text.partition("E")
    if "." not in mantissa:
        mantissa += "."
    return mantissa + (e + exponent if e else "")


_STYLE_CHAIN = ("FILL_AREA_STYLE_COLOUR('',#{})", "FILL_AREA_STYLE('',(#{}))", "SURFACE_STYLE_FILL_AREA(#{})",
                "SURFACE_SIDE_STYLE('',(#{}))", "SURFACE_STYLE_USAGE(.BOTH.,#{})", "PRESENTATION_STYLE_ASSIGNMENT((#{}))")
"""A colour's style, from its `COLOUR_RGB` to the assignment a styled item names, as OCCT writes it."""


def colour_records(first: int, faces: list[int], colours: list[tuple[float, float, float]], context: int) -> bytes:
    """The records that colour `faces` (STEP numbers) with `colours` (sRGB, one per face):
    per colour one style (`PRESENTATION_STYLE_ASSIGNMENT` of a surface fill, as OCCT's
    writer builds it for each face), per face a `STYLED_ITEM` naming its colour's style,
    and the presentation listing them in the shape representation's `context`; numbered
    from `first`. OCCT's own colouring (`STEPCAFControl_Writer` with colours) writes the
    seven records of a style for every face: 30 x 30 grid, 383,000 records and a third
    of the transfer's time."""
    if not faces:  # nothing to colour (a model of rods alone): no empty presentation either
        return b""
    lines: list[bytes] = []
    number = first - 1
    style_of: dict[tuple[float, float, float], int] = {}
    for colour in dict.fromkeys(colours):  # each colour once, in the order first used
        rgb = ",".join(_real(c) for c in colour)
        number += 1
        lines.append(f"#{number} = COLOUR_RGB('',{rgb});\n".encode("ascii"))
        for record in _STYLE_CHAIN:  # each record names the one before it
            number += 1
            lines.append(f"#{number} = {record.format(number - 1)};\n".encode("ascii"))
        style_of[colour] = number
    items = []
    for face, colour in zip(faces, colours):
        number += 1
        items.append(number)
        lines.append(f"#{number} = STYLED_ITEM('color',(#{style_of[colour]}),#{face});\n".encode("ascii"))
    number += 1
    lines.append(_record(number, "MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION", items, f",#{context}"))
    return b"".join(lines)


def _rewrite(path: Path, out: Path, replace: list[tuple[tuple[int, int], bytes]], data_end: int,
             appended: list[bytes]) -> None:
    """`path` to `out` with the byte ranges `replace` lists (in order) replaced by their
    text and `appended` put before the data section's end (at byte `data_end`), the rest
    copied a block at a time."""
    cuts = replace + [((data_end, data_end), b"".join(appended))]
    cuts.sort(key=lambda cut: cut[0])
    with open(path, "rb") as source, open(out, "wb") as target:
        at = 0
        for (start, end), text in cuts:
            _copy(source, target, at, start)
            target.write(text)
            at = end
        _copy(source, target, at, None)


def _copy(source, target, start: int, end: int | None) -> None:
    source.seek(start)
    left = None if end is None else end - start
    while left is None or left > 0:
        block = source.read(BLOCK if left is None else min(BLOCK, left))
        if not block:
            return
        target.write(block)
        if left is not None:
            left -= len(block)
