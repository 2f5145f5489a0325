"""Nastran bulk data (.bdf) writer (own code; meshio 5.3.5's Nastran writer fails
on numpy 2).

The deck (units N, mm, t, s):
- a ``$`` comment header naming the tool, then (``skeleton=True``, the default)
  ``SOL 101`` / ``CEND`` / a one-line case control, then ``BEGIN BULK``;
- ``MAT1`` 1: steel, E = 206000 N/mm2, nu = 0.3, rho = 7.85e-9 t/mm3 (G from E, nu);
- ``PSHELL`` 1..P: one per distinct shell thickness, in ascending thickness,
  MID1 = MID2 = 1 (membrane and bending; MID3 blank);
- ``PBAR`` P+1 (only if there are beams): the default rod section, a solid flat
  bar ``beam_section = (height, width)`` = 100 x 10 mm: A = 1000 mm2,
  I1 = 10*100^3/12 = 833333.3 mm4 (height along the element y axis, i.e. the
  orientation vector), I2 = 100*10^3/12 = 8333.333 mm4,
  J = 100*10^3/3*(1 - 0.63*0.1 + 0.052*0.1^5) = 31233.35 mm4;
- ``GRID*`` (large field, 16 characters per number): node id = index + 1, basic
  coordinate system;
- ``CQUAD4`` 1..Q, ``CTRIA3`` Q+1..Q+T (PID of the element's thickness),
  ``CBAR`` Q+T+1..Q+T+B with the orientation vector (X1, X2, X3) perpendicular to
  the bar (`_common.beam_orientations`: the global axis least aligned with the
  bar, ties to z then y then x, made perpendicular);
- ``PLOTEL`` after the beams: the imprint-line edges, plot-only geometric
  markers (only if ``ShellMesh.line_edges`` has any);
- ``$ point:<id> = GRID <n>`` comments for the response points; ``ENDDATA``.

Numbers are formatted deterministically (`_common.real`), so the same mesh gives
a byte-identical deck.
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
    bar_properties,
    beam_orientations,
    check,
    int_array,
    line_edge_arrays,
    real,
    shell_thickness,
)

FORMAT = "bdf"
SUFFIXES = (".bdf", ".nas")

MAX_ID = 99_999_999


def _small(name: str, *fields) -> str:
    """A small-field card: 8-character fields; ints right-aligned, floats as the
    most precise text that fits, None blank."""
    out = [f"{name:<8}"]
    for v in fields:
        if v is None:
            out.append(" " * 8)
        elif isinstance(v, (int, np.integer)):
            s = str(int(v))
            if len(s) > 8:
                raise ValueError(f"{name}: integer {s} does not fit in 8 characters")
            out.append(f"{s:>8}")
        elif isinstance(v, str):
            out.append(f"{v:>8}")
        else:
            out.append(f"{real(v, 8):>8}")
    return "".join(out).rstrip() + "\n"


def _grid(nid: int, x: float, y: float, z: float) -> str:
    return (
        f"{'GRID*':<8}{nid:>16}{'':16}{real(x, 16):>16}{real(y, 16):>16}\n"
        f"{'*':<8}{real(z, 16):>16}\n"
    )


def write(
    mesh: ShellMesh,
    path: str | os.PathLike,
    beam_section: tuple[float, float] = (BAR_HEIGHT, BAR_WIDTH),
    skeleton: bool = True,
) -> None:
    """Write `mesh` to `path` as a Nastran deck (see the module doc)."""
    check(mesh)
    nodes = np.asarray(mesh.nodes, dtype=np.float64)
    quads, trias, beams = int_array(mesh.quads, 4), int_array(mesh.trias, 3), int_array(mesh.beams, 2)
    nq, nt, nb = len(quads), len(trias), len(beams)
    lines = line_edge_arrays(mesh)
    n_plotel = sum(len(e) for _, e in lines)
    if len(nodes) > MAX_ID or nq + nt + nb + n_plotel > MAX_ID:
        raise ValueError("too many nodes or elements for 8-character Nastran ids")
    thick = shell_thickness(mesh)
    thicknesses = sorted(set(thick.tolist()))
    pid_of = {t: k + 1 for k, t in enumerate(thicknesses)}
    bar_pid = len(thicknesses) + 1
    orient = beam_orientations(mesh)
    bar = bar_properties(*beam_section)

    with atomic_open(path) as f:
        w = f.write
        w(f"$ Nastran bulk data written by {TOOL}\n")
        w(f"$ {len(nodes)} GRID, {nq} CQUAD4, {nt} CTRIA3, {nb} CBAR, {n_plotel} PLOTEL\n")
        w("$ units: N, mm, t, s\n")
        if skeleton:
            w("SOL 101\nCEND\n")
            w(f"TITLE = {TOOL}\n")
            w("ECHO = NONE\n")
        w("BEGIN BULK\n")
        w("$ material: steel\n")
        w(_small("MAT1", 1, STEEL_E, None, STEEL_NU, STEEL_RHO))
        if thicknesses:
            w("$ shell properties: one PSHELL per thickness\n")
        for t in thicknesses:
            w(_small("PSHELL", pid_of[t], 1, t, 1))
        if nb:
            h, b = beam_section
            w(f"$ default rod section: flat bar {real(h)} x {real(b)} (height along the CBAR y axis)\n")
            w(_small("PBAR", bar_pid, 1, bar["A"], bar["I1"], bar["I2"], bar["J"]))
        if len(nodes):
            w("$ nodes\n")
        w("".join(_grid(i + 1, x, y, z) for i, (x, y, z) in enumerate(nodes.tolist())))
        if nq + nt:
            w("$ shells\n")
        for i, q in enumerate(quads.tolist()):
            w(_small("CQUAD4", i + 1, pid_of[thick[i]], *[g + 1 for g in q]))
        for j, t3 in enumerate(trias.tolist()):
            w(_small("CTRIA3", nq + j + 1, pid_of[thick[nq + j]], *[g + 1 for g in t3]))
        if nb:
            w("$ rods\n")
        for k, (a, b) in enumerate(beams.tolist()):
            v = orient[k]
            w(_small("CBAR", nq + nt + k + 1, bar_pid, a + 1, b + 1, float(v[0]), float(v[1]), float(v[2])))
        eid = nq + nt + nb
        for lid, edges in lines:
            w(f"$ line:{lid} (geometric marker)\n")
            for a, b in edges.tolist():
                eid += 1
                w(_small("PLOTEL", eid, a + 1, b + 1))
        if mesh.point_nodes:
            w("$ response points\n")
        for pid in sorted(mesh.point_nodes):
            w(f"$ point:{pid} = GRID {int(mesh.point_nodes[pid]) + 1}\n")
        w("ENDDATA\n")
