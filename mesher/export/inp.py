"""Abaqus / CalculiX input (.inp) writer: the model definition, no step.

The analyst appends a ``*STEP`` ... ``*END STEP``. Contents (units N, mm, t, s):
- ``*HEADING``;
- ``*NODE, NSET=NALL``: node id = index + 1;
- ``*ELEMENT, TYPE=S4`` (quads, ids 1..Q), ``TYPE=S3`` (trias, Q+1..Q+T),
  ``TYPE=B31`` (beams, Q+T+1..Q+T+B);
- ``*ELSET`` per group with elements: ``PLATE_17``, ``ROD_3``, ``LINE_5``
  (kind upper-cased, ``_``, id; a negative id is written ``M<id>``);
- ``*ELSET`` per shell thickness: ``SHELL_T10``, ``SHELL_T12P5`` (the thickness'
  shortest text, ``.`` -> ``P``), in ascending thickness;
- ``*NSET`` per response point (``POINT_126``) and per imprint line
  (``LINE_5``: the nodes along the line; the line itself is only a marker);
- ``*MATERIAL, NAME=STEEL``: ``*ELASTIC`` 206000, 0.3 and ``*DENSITY`` 7.85e-9;
- ``*SHELL SECTION`` per thickness elset;
- ``*BEAM SECTION, SECTION=RECT`` with the default rod section ``beam_section``
  = (100, 10): 100 mm along the first section axis n1, 10 mm along n2. The
  direction line (n1) is perpendicular to the beam (`_common.beam_orientations`);
  a rod group whose beams all get the same n1 has one section on its elset
  (``ROD_3``), otherwise it is split into elsets ``ROD_3_N1``, ``ROD_3_N2``, ...
  of equal n1, each with its own section.

Data lines hold at most 16 entries and are far shorter than 256 characters;
numbers have at most 20 characters (CalculiX reads 20-character fields).
"""
from __future__ import annotations

import os

import numpy as np

from ..mesh import ShellMesh
from ._common import (
    BAR_HEIGHT,
    BAR_WIDTH,
    STEEL_E,
    STEEL_NU,
    STEEL_RHO,
    TOOL,
    atomic_open,
    beam_orientations,
    check,
    collect,
    int_array,
    real,
    set_name,
    shell_thickness,
)

FORMAT = "inp"
SUFFIXES = (".inp",)

PER_LINE = 16
MATERIAL = "STEEL"


def _r(x: float) -> str:
    return real(x, 20)


def _id_lines(ids) -> str:
    ids = [str(int(i)) for i in ids]
    return "".join(", ".join(ids[k : k + PER_LINE]) + "\n" for k in range(0, len(ids), PER_LINE))


def thickness_set_name(t: float) -> str:
    s = real(t)
    if s.endswith("."):
        s = s[:-1]
    elif s.endswith(".0"):
        s = s[:-2]
    return "SHELL_T" + s.replace(".", "P").replace("-", "M").replace("+", "")


def write(
    mesh: ShellMesh,
    path: str | os.PathLike,
    beam_section: tuple[float, float] = (BAR_HEIGHT, BAR_WIDTH),
    heading: str | None = None,
) -> None:
    """Write `mesh` to `path` as an Abaqus/CalculiX model (see the module doc)."""
    check(mesh)
    nodes = np.asarray(mesh.nodes, dtype=np.float64)
    quads, trias, beams = int_array(mesh.quads, 4), int_array(mesh.trias, 3), int_array(mesh.beams, 2)
    nq, nt, nb = len(quads), len(trias), len(beams)
    thick = shell_thickness(mesh)
    orient = beam_orientations(mesh)
    h, b = (float(v) for v in beam_section)
    if not (h > 0 and b > 0):
        raise ValueError(f"beam section must have positive sizes, got {beam_section}")
    sets = collect(mesh)

    elsets: list[tuple[str, list[int]]] = []
    nsets: list[tuple[str, list[int]]] = []
    beam_sections: list[tuple[str, np.ndarray]] = []
    for c in sets:
        name = set_name(c.kind, c.id)
        members = [i + 1 for i in c.quads] + [nq + i + 1 for i in c.trias] + [nq + nt + i + 1 for i in c.beams]
        if members:
            elsets.append((name, sorted(members)))
        if c.beams:
            classes: dict[tuple, list[int]] = {}
            for i in c.beams:
                key = tuple((np.round(orient[i], 6) + 0.0).tolist())
                classes.setdefault(key, []).append(i)
            if len(classes) == 1:
                (idx,) = classes.values()
                beam_sections.append((name, orient[idx[0]]))
            else:
                for k, idx in enumerate(classes.values(), start=1):
                    sub = f"{name}_N{k}"
                    elsets.append((sub, [nq + nt + i + 1 for i in idx]))
                    beam_sections.append((sub, orient[idx[0]]))
        if c.point_node is not None:
            nsets.append((name, [c.point_node + 1]))
        if c.line_edges:
            line_nodes = np.unique(np.concatenate([e.ravel() for e in c.line_edges])) + 1
            nsets.append((name, line_nodes.tolist()))

    thicknesses = sorted(set(thick.tolist()))
    shell_sets = []
    for t in thicknesses:
        name = thickness_set_name(t)
        shell_sets.append((name, t, (np.flatnonzero(thick == t) + 1).tolist()))

    with atomic_open(path) as f:
        w = f.write
        w("*HEADING\n")
        w((heading or f"{TOOL}: {len(nodes)} nodes, {nq} S4, {nt} S3, {nb} B31").replace("\n", " ")[:200] + "\n")
        w(f"** written by {TOOL}; units N, mm, t, s; no *STEP: append one\n")
        if len(nodes):
            w("*NODE, NSET=NALL\n")
            w("".join(f"{i + 1}, {_r(x)}, {_r(y)}, {_r(z)}\n" for i, (x, y, z) in enumerate(nodes.tolist())))
        for etype, conn, first in (("S4", quads, 1), ("S3", trias, nq + 1), ("B31", beams, nq + nt + 1)):
            if len(conn) == 0:
                continue
            w(f"*ELEMENT, TYPE={etype}\n")
            w("".join(", ".join(map(str, [first + k, *(g + 1 for g in row)])) + "\n" for k, row in enumerate(conn.tolist())))
        for name, ids in elsets:
            w(f"*ELSET, ELSET={name}\n")
            w(_id_lines(ids))
        for name, _, ids in shell_sets:
            w(f"*ELSET, ELSET={name}\n")
            w(_id_lines(ids))
        for name, ids in nsets:
            w(f"*NSET, NSET={name}\n")
            w(_id_lines(ids))
        w(f"*MATERIAL, NAME={MATERIAL}\n")
        w(f"*ELASTIC\n{_r(STEEL_E)}, {_r(STEEL_NU)}\n")
        w(f"*DENSITY\n{_r(STEEL_RHO)}\n")
        for name, t, _ in shell_sets:
            w(f"*SHELL SECTION, ELSET={name}, MATERIAL={MATERIAL}\n{_r(t)}\n")
        if beam_sections:
            w(f"** default rod section: solid rectangle {_r(h)} (along n1) x {_r(b)} (along n2)\n")
        for name, n1 in beam_sections:
            w(f"*BEAM SECTION, ELSET={name}, MATERIAL={MATERIAL}, SECTION=RECT\n")
            w(f"{_r(h)}, {_r(b)}\n")
            w(", ".join(_r(v) for v in n1) + "\n")
