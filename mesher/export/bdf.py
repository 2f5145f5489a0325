"""Nastran bulk data (.bdf) writer (own code; meshio 5.3.5's Nastran writer fails
on numpy 2).

The deck (units N, mm, t, s):
- a ``$`` comment header naming the tool and listing the sets, then (``skeleton=True``,
  the default) ``SOL 101`` / ``CEND`` / a one-line case control, then ``BEGIN BULK``;
- ``MAT1`` 1..M: one per material used, by name (steel: E = 206000 N/mm2, nu = 0.3,
  rho = 7.85e-9 t/mm3; G from E, nu), each named in a comment;
- ``PSHELL`` 1..P: one per distinct shell thickness and material, in ascending
  thickness, MID1 = MID2 = the material (membrane and bending; MID3 blank);
- one property per rod, from P+1: a flat bar is ``PBARL`` type ``BAR``
  (DIM1 = thickness along the element z, DIM2 = height along y) on ``CBAR``s; a tee is
  ``PBEAML`` type ``T`` (DIM1 = flange width, DIM2 = height, DIM3 = flange thickness,
  DIM4 = web thickness, flange at +y), an angle ``PBEAML`` type ``L`` (DIM1 = flange
  width, DIM2 = height, DIM3 = flange thickness, DIM4 = web thickness, flange at y = 0
  reaching to +z), a bulb its equivalent angle, on ``CBEAM``s; the profile's area,
  inertias and torsion constant in a comment;
- ``GRID*`` (large field, 16 characters per number): node id = index + 1, basic
  coordinate system;
- ``CQUAD4`` 1..Q, ``CTRIA3`` Q+1..Q+T (PID of the element's thickness and material),
  ``CBAR``/``CBEAM`` Q+T+1..Q+T+B with the orientation vector (X1, X2, X3) along the
  web (for an angle or bulb: against it, since Nastran's L has its flange at y = 0; the
  end nodes swapped where that puts the flange on the wrong side) and the offsets
  ``WA`` = ``WB`` (basic coordinates) from the nodes on the plate's mid-plane to the
  section's reference point (BAR: its centre; T: the flange's mid-plane; L: where the
  legs' centre lines meet) standing on the plate's face;
- ``PLOTEL`` after the beams: the imprint-line edges, plot-only geometric
  markers (only if ``ShellMesh.line_edges`` has any);
- ``SET1`` cards, each named in the comment before it: element sets ``PLATE_17``,
  ``ROD_3``, ``SHELL_T10``, ``MAT_STEEL``; node sets ``PLATE_17_SIDE_k``,
  ``PLATE_17_BOUNDARY``, ``ROD_3_NODES``, ``LINE_5``, ``POINT_126`` (as in the .inp);
- ``$ point:<id> = GRID <n>`` comments for the response points; ``ENDDATA``.

Numbers are formatted deterministically (`_common.real`), so the same mesh gives
a byte-identical deck.
"""
from __future__ import annotations

import os

import numpy as np

from ..mesh import ShellMesh
from ..sections import Profile, equivalent_angle, section_properties
from ._common import (
    TOOL,
    atomic_open,
    beam_flanges,
    beam_orientations,
    beam_plate_offsets,
    check,
    collect,
    element_materials,
    group_profile,
    int_array,
    line_edge_arrays,
    material_set_name,
    plate_side_sets,
    real,
    set_name,
    shell_thickness,
    used_materials,
    shared_reprs,
    write_real_rows,
    write_table,
)
from .inp import thickness_set_name

FORMAT = "bdf"
SUFFIXES = (".bdf", ".nas")

MAX_ID = 99_999_999


def _small(name: str, *fields) -> str:
    """A small-field card: 8-character fields; ints right-aligned, floats as the
    most precise text that fits, None blank. More than 8 fields continue on lines
    whose first field is blank."""
    fields = list(fields)
    while fields and fields[-1] is None:
        fields.pop()
    out = [f"{name:<8}"]
    for k, v in enumerate(fields):
        if k and k % 8 == 0:
            out.append("\n" + " " * 8)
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
    return "\n".join(line.rstrip() for line in "".join(out).split("\n")) + "\n"


def _whole_numbers_card(name: str, ids: list[int]) -> str:
    """`_small(name, *ids)` for whole numbers only (a SET1 lists thousands), as fast as
    formatting allows."""
    ids = np.asarray(ids, dtype=np.int64).tolist()
    too_wide = [i for i in ids if not -9_999_999 <= i <= 99_999_999]
    if too_wide:
        raise ValueError(f"{name}: integer {too_wide[0]} does not fit in 8 characters")
    if not ids:
        return f"{name}\n"
    full, part = divmod(len(ids), 8)
    fields = "\n        ".join(["%8d" * 8] * full + (["%8d" * part] if part else []))
    return f"{name:<8}" + fields % tuple(ids) + "\n"


def _grid(nid: int, x: float, y: float, z: float) -> str:
    return (
        f"{'GRID*':<8}{nid:>16}{'':16}{real(x, 16):>16}{real(y, 16):>16}\n"
        f"{'*':<8}{real(z, 16):>16}\n"
    )


def nastran_section(profile: Profile) -> tuple[str, str, list[float], float]:
    """(element card, section type, dimensions, reference point's height above the web's
    foot) of a profile."""
    if profile.shape == "flat_bar":
        return "CBAR", "BAR", [profile.tw, profile.h], profile.h / 2.0
    if profile.shape == "tee":
        return "CBEAM", "T", [profile.bf, profile.h, profile.tf, profile.tw], profile.h - profile.tf / 2.0
    angle = equivalent_angle(profile) if profile.shape == "bulb" else profile
    return "CBEAM", "L", [angle.bf, angle.h, angle.tf, angle.tw], angle.h - angle.tf / 2.0


def write(
    mesh: ShellMesh,
    path: str | os.PathLike,
    beam_section: tuple[float, float] | None = None,
    skeleton: bool = True,
) -> None:
    """Write `mesh` to `path` as a Nastran deck (see the module doc). `beam_section` =
    (height, width) overrides every rod's profile with that flat bar."""
    check(mesh)
    nodes = np.asarray(mesh.nodes, dtype=np.float64)
    quads, trias, beams = int_array(mesh.quads, 4), int_array(mesh.trias, 3), int_array(mesh.beams, 2)
    nq, nt, nb = len(quads), len(trias), len(beams)
    lines = line_edge_arrays(mesh)
    n_plotel = sum(len(e) for _, e in lines)
    if len(nodes) > MAX_ID or nq + nt + nb + n_plotel > MAX_ID:
        raise ValueError("too many nodes or elements for 8-character Nastran ids")
    thick = shell_thickness(mesh)
    el_material = element_materials(mesh)
    materials = used_materials(mesh)
    mid_of = {m.name: k + 1 for k, m in enumerate(materials)}
    shell_keys = sorted({(t, el_material[i]) for i, t in enumerate(thick.tolist())})
    pid_of = {key: k + 1 for k, key in enumerate(shell_keys)}
    web = beam_orientations(mesh)
    flange = beam_flanges(mesh, web)
    plate_offset = beam_plate_offsets(mesh)
    beam_group = np.asarray(mesh.beam_group, dtype=np.int64)
    rod_groups = sorted(set(beam_group.tolist()))
    rod_pid = {gi: len(shell_keys) + k + 1 for k, gi in enumerate(rod_groups)}
    sets = collect(mesh)
    set_cards = _set_cards(mesh, sets, thick, el_material, nq, nt)

    with atomic_open(path) as f:
        w = f.write
        w(f"$ Nastran bulk data written by {TOOL}\n")
        w(f"$ {len(nodes)} GRID, {nq} CQUAD4, {nt} CTRIA3, {nb} CBAR/CBEAM, {n_plotel} PLOTEL\n")
        w("$ units: N, mm, t, s\n")
        w("$ sets (SET1, named in the comment before each; docs/decks.md):\n")
        w("$   elements PLATE_<id>, ROD_<id>, SHELL_T<t>, MAT_<material>\n")
        w("$   nodes PLATE_<id>_SIDE_<k> (corner k to k+1), PLATE_<id>_BOUNDARY,\n")
        w("$         ROD_<id>_NODES, LINE_<id>, POINT_<id>\n")
        w("$ shell normals agree across each sheet of coplanar plates;\n")
        w("$ beams stand on their plate's face (offsets WA = WB)\n")
        if skeleton:
            w("SOL 101\nCEND\n")
            w(f"TITLE = {TOOL}\n")
            w("ECHO = NONE\n")
        w("BEGIN BULK\n")
        for m in materials:
            note = "" if m.yield_stress is None else f", yield stress {real(m.yield_stress)}"
            w(f"$ material {mid_of[m.name]}: {m.name}{note}\n")
            w(_small("MAT1", mid_of[m.name], m.E, None, m.nu, m.rho))
        if shell_keys:
            w("$ shell properties: one PSHELL per thickness and material\n")
        for t, m in shell_keys:
            w(_small("PSHELL", pid_of[(t, m)], mid_of[m], t, mid_of[m]))
        profiles = {}
        for gi in rod_groups:
            group = mesh.groups[gi]
            profile = _profile(group, beam_section)
            profiles[gi] = profile
            card, kind, dims, _ = nastran_section(profile)
            s = section_properties(profile)
            w(f"$ {group.name}: {profile.label()}\n")
            w(f"$   A {s.A:.7g}, I1 {s.Iyy:.7g}, I2 {s.Izz:.7g}, I12 {s.Iyz:.7g}, J {s.J:.7g}\n")
            name = "PBARL" if card == "CBAR" else "PBEAML"
            w(_small(name, rod_pid[gi], mid_of[group.material], None, kind, None, None, None, None, *dims, 0.0))
        if len(nodes):
            w("$ nodes\n")
        # `_grid`'s cards, a block at a time
        write_real_rows(w, nodes, "GRID*   %16d" + " " * 16 + "%16s%16s\n*       %16s\n", width=16,
                        numbers=np.arange(1, len(nodes) + 1), reprs=shared_reprs(nodes))
        if nq + nt:
            w("$ shells\n")
        pids = np.array([pid_of[key] for key in zip(thick.tolist(), el_material)], dtype=np.int64)
        # every id fits 8 characters (MAX_ID): the cards as `_small` writes them, field by field
        write_table(w, [np.arange(1, nq + 1), pids[:nq], *(quads + 1).T], "CQUAD4  " + "%8d" * 6 + "\n")
        write_table(w, [np.arange(nq + 1, nq + nt + 1), pids[nq:], *(trias + 1).T], "CTRIA3  " + "%8d" * 5 + "\n")
        if nb:
            w("$ rods\n")
        for k, (a, b) in enumerate(beams.tolist()):
            gi = int(beam_group[k])
            card, kind, _, height = nastran_section(profiles[gi])
            v = web[k] if kind != "L" else -web[k]
            if kind == "L" and float(np.cross(nodes[b] - nodes[a], v) @ flange[k]) < 0:
                a, b = b, a  # Nastran's L reaches to +z = x cross y
            lift = float(plate_offset[k]) + height if plate_offset[k] > 0 else 0.0
            if kind != "BAR" and not plate_offset[k] > 0:
                lift = height - profiles[gi].h / 2.0  # a pillar: its height centred on the nodes
            wa = (lift * web[k]).tolist() if lift else [None, None, None]
            w(_small(card, nq + nt + k + 1, rod_pid[gi], a + 1, b + 1, float(v[0]), float(v[1]), float(v[2]), None,
                     None, None, *[None if x is None else float(x) for x in wa],
                     *[None if x is None else float(x) for x in wa]))
        eid = nq + nt + nb
        for lid, edges in lines:
            w(f"$ line:{lid} (geometric marker)\n")
            for a, b in edges.tolist():
                eid += 1
                w(_small("PLOTEL", eid, a + 1, b + 1))
        for sid, (name, what, ids) in enumerate(set_cards, start=1):
            w(f"$ SET1 {sid} = {name} ({what})\n")
            w(_whole_numbers_card("SET1", [sid, *ids]))
        if mesh.point_nodes:
            w("$ response points\n")
        for pid in sorted(mesh.point_nodes):
            w(f"$ point:{pid} = GRID {int(mesh.point_nodes[pid]) + 1}\n")
        w("ENDDATA\n")


def _profile(group, beam_section) -> Profile:
    if beam_section is not None:
        h, b = (float(v) for v in beam_section)
        if not (h > 0 and b > 0):
            raise ValueError(f"beam section must have positive sizes, got {beam_section}")
        return Profile("flat_bar", h, b)
    return group_profile(group)


def _set_cards(mesh: ShellMesh, sets, thick, el_material, nq: int, nt: int) -> list[tuple[str, str, list[int]]]:
    """(name, "elements" | "GRID", 1-based ids) of every set, in the .inp's names."""
    out = []
    for c in sets:
        name = set_name(c.kind, c.id)
        members = [i + 1 for i in c.quads] + [nq + i + 1 for i in c.trias] + [nq + nt + i + 1 for i in c.beams]
        if members:
            out.append((name, "elements", sorted(members)))
    for t in sorted(set(thick.tolist())):
        out.append((thickness_set_name(t), "elements", (np.flatnonzero(thick == t) + 1).tolist()))
    for m in sorted(set(el_material)):
        out.append((material_set_name(m), "elements", [i + 1 for i, n in enumerate(el_material) if n == m]))
    beams = int_array(mesh.beams, 2)
    for c in sets:
        name = set_name(c.kind, c.id)
        if c.beams:
            out.append((f"{name}_NODES", "GRID", sorted({int(n) + 1 for n in beams[c.beams].ravel().tolist()})))
        if c.point_node is not None:
            out.append((name, "GRID", [c.point_node + 1]))
        if c.line_edges:
            out.append((name, "GRID", (np.unique(np.concatenate([e.ravel() for e in c.line_edges])) + 1).tolist()))
    out += [(name, "GRID", [n + 1 for n in ids]) for name, ids in plate_side_sets(mesh)]
    return out
