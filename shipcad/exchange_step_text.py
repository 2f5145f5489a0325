"""The STEP file's open shells regrouped into manifold patches, on the written text.

`cad_export.step_shells_as_patches` does the same on the transferred model, but every
shell it adds costs two calls that hand a STEP entity to OCCT as a `Standard_Transient`,
which pybind resolves in about 2 ms each (30 x 30 grid: 3,800 shells, 15 s). Here the
writer writes the shells it made (one per connected set of faces), and the file is
then rewritten: each surface model lists its shell and one new open shell per further
patch, each shell keeps its first patch's faces, and the new shells are appended after
the last entity, numbered on from it, as `AddEntity` would have put them. Records are
laid out as OCCT's writer lays them (`_record`), so the file is byte for byte the one
the model route writes.

The patches come from the BREP side (`exchange_shells.shell_patches`); before touching
the file, each surface model's shell is checked to hold exactly the faces expected, by
name and in order. Anything else (a surface model with several shells, a face missing)
answers False and the caller takes the model route.
"""
from __future__ import annotations

import re
from pathlib import Path

LINE_LIMIT = 72
"""OCCT's STEP writer starts a new line before a token that would pass this column."""

_FIRST_LINE = re.compile(rb"#(\d+) = (OPEN_SHELL|SHELL_BASED_SURFACE_MODEL|ADVANCED_FACE)\(")
_FACE_NAME = re.compile(rb"#\d+ = ADVANCED_FACE\('((?:[^']|'')*)'")
_REFS = re.compile(rb"#(\d+)")


def _record(number: int, kind: str, refs: list[int]) -> bytes:
    """`#N = KIND('',(#a,#b,...));` wrapped the way OCCT's StepData_StepWriter wraps it:
    a token that would pass column 72 starts a new line, indented 4 inside the list and
    2 for the record's closing `);`."""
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
    add(");", "  ")
    lines.append(line)
    return ("\n".join(lines) + "\n").encode("ascii")


def _step_string(text: str) -> bytes | None:
    """A name as the STEP file spells it; None for what this reader does not decode."""
    try:
        return text.replace("\\", "\\\\").replace("'", "''").encode("ascii")
    except UnicodeEncodeError:
        return None


def _scan(path: Path):
    """(surface models [(number, shell refs)], open shells {number: face refs},
    face names {number: name}, last entity number) of a written STEP file."""
    models: list[tuple[int, list[int]]] = []
    shells: dict[int, list[int]] = {}
    names: dict[int, bytes] = {}
    last_line = b""

    def keep(number: int, kind: bytes, text: bytes) -> None:
        refs = [int(r) for r in _REFS.findall(text)]
        if kind == b"OPEN_SHELL":
            shells[number] = refs
        else:
            models.append((number, refs))

    with open(path, "rb") as file:
        pending: tuple[int, bytes, list[bytes]] | None = None
        for line in file:
            if pending is not None:
                pending[2].append(line)
                if line.endswith(b";\n"):
                    keep(pending[0], pending[1], b"".join(pending[2]))
                    pending = None
                continue
            if not line.startswith(b"#"):
                continue
            last_line = line
            if b"_FACE(" not in line and b"SHELL" not in line:
                continue
            found = _FIRST_LINE.match(line)
            if found is None:
                continue
            number, kind = int(found.group(1)), found.group(2)
            if kind == b"ADVANCED_FACE":
                name = _FACE_NAME.match(line)
                if name is not None:
                    names[number] = name.group(1)
            elif line.endswith(b";\n"):
                keep(number, kind, line[found.end():])
            else:
                pending = (number, kind, [line[found.end():]])
    last = int(last_line[1:last_line.index(b" ")]) if last_line else 0
    return models, shells, names, last


def regroup_shells(path: Path, out: Path, patches: list[list[list[int]]], names: list[list[str]]) -> bool:
    """Write `path` to `out` with every surface model's open shell split into its manifold
    patches: `patches[s]` the patches (face positions in the shell) of the s-th surface
    model's shell, `names[s]` the names of that shell's faces in order. False (and `out`
    untouched) when the file is not laid out as expected."""
    models, shells, face_names, last = _scan(path)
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
    _rewrite(path, out, replace, appended)
    return True


def _rewrite(path: Path, out: Path, replace: dict[int, bytes], appended: list[bytes]) -> None:
    with open(path, "rb") as source, open(out, "wb") as target:
        skipping = False
        in_data = False
        for line in source:
            if skipping:
                skipping = not line.endswith(b";\n")
                continue
            if line.startswith(b"#") and b"SHELL" in line:
                found = _FIRST_LINE.match(line)
                if found is not None and int(found.group(1)) in replace:
                    target.write(replace[int(found.group(1))])
                    skipping = not line.endswith(b";\n")
                    continue
            elif line == b"DATA;\n":
                in_data = True
            elif in_data and line == b"ENDSEC;\n":
                target.writelines(appended)
                in_data = False
            target.write(line)
