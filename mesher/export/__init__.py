"""Mesh exporters: a small registry of writers, in the style of meshio.

    from mesher.export import write
    write(mesh, "out/model.msh")            # format from the suffix
    write(mesh, "out/model.dat", fmt="bdf")  # or named
    write(mesh, "out/model.inp", beam_section=(150.0, 12.0))

Formats (`WRITERS` key: module):
- ``msh``: gmsh MSH 4.1 ASCII, one physical group per group/line/point (`msh`);
- ``vtu``: VTK XML unstructured grid through meshio, with cell data (`vtu`);
- ``bdf``: Nastran bulk data deck (`bdf`);
- ``inp``: Abaqus/CalculiX model definition without a step (`inp`).

A writer module declares `FORMAT`, `SUFFIXES` and `write(mesh, path, ...)`; listing
it in `_MODULES` registers it, and the mesh stage writes every registered format.
An OS error while writing (disk full) is a `WriteError` naming the file and format.

Common to all writers:
- atomic: the file is written under a temporary name in the target's folder and
  renamed into place at the end; on an error nothing is left under the final
  name (an existing file there is kept as it was);
- deterministic: the same mesh gives byte-identical files (no dates, fixed
  number formatting);
- numbering: nodes 1..N in array order; elements quads 1..Q, trias Q+1..Q+T,
  beams Q+T+1..Q+T+B (then imprint-line edges where a format writes them);
- units: N, mm, t, s; default material steel E = 206000 N/mm2, nu = 0.3,
  rho = 7.85e-9 t/mm3; default rod section a flat bar 100 x 10 mm.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from ..mesh import ShellMesh
from . import bdf, inp, msh, vtu
from ._common import atomic_path, numbers_shared

Writer = Callable[..., None]


class WriteError(RuntimeError):
    """A mesh file could not be written; the message names the file and the format."""

    def __init__(self, path, fmt: str, reason: str):
        self.path, self.format, self.reason = Path(path), fmt, reason
        super().__init__(f"{Path(path).name}: cannot write {fmt}: {reason}")


_MODULES = (msh, vtu, bdf, inp)
"""The writers; each module declares its FORMAT, SUFFIXES and write()."""

WRITERS: dict[str, Writer] = {mod.FORMAT: mod.write for mod in _MODULES}
"""Format name -> writer, in the order the mesh stage writes them."""

SUFFIXES: dict[str, str] = {suffix: mod.FORMAT for mod in _MODULES for suffix in mod.SUFFIXES}
"""File suffix -> format name (``.nas`` is also Nastran)."""


def format_for(path: str | os.PathLike, fmt: str | None = None) -> str:
    """The format name for `path`: `fmt` if given, else from the suffix."""
    if fmt is not None:
        key = fmt.lower().lstrip(".")
        key = SUFFIXES.get("." + key, key)
        if key not in WRITERS:
            raise ValueError(f"unknown mesh format {fmt!r}; known: {', '.join(WRITERS)}")
        return key
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(
            f"cannot tell the mesh format from {str(path)!r}; use a suffix in "
            f"{', '.join(sorted(SUFFIXES))} or pass fmt="
        )
    return SUFFIXES[suffix]


def write(mesh: ShellMesh, path: str | os.PathLike, fmt: str | None = None, **options) -> Path:
    """Write `mesh` to `path` in format `fmt` (default: from the suffix) and
    return the path. `options` go to the writer (e.g. ``beam_section`` for bdf and
    inp, ``binary``/``compression`` for vtu, ``skeleton`` for bdf)."""
    key = format_for(path, fmt)
    try:
        WRITERS[key](mesh, path, **options)
    except OSError as exc:  # disk full, no permission: name the file and the format
        raise WriteError(path, key, exc.strerror or str(exc)) from exc
    return Path(path)


__all__ = ["SUFFIXES", "WRITERS", "WriteError", "atomic_path", "format_for", "numbers_shared", "write"]
