"""Abaqus / CalculiX input (.inp) writer: the model definition, no step.

The analyst appends a ``*STEP`` ... ``*END STEP``. Contents (units N, mm, t, s); the
sets are listed in the deck's header comments too, and in docs/decks.md:
- ``*HEADING``;
- ``*NODE, NSET=NALL``: node id = index + 1;
- ``*ELEMENT, TYPE=S4`` (quads, ids 1..Q), ``TYPE=S3`` (trias, Q+1..Q+T),
  ``TYPE=B31`` (beams, Q+T+1..Q+T+B; then the flange beams of the angles, tees and bulbs);
- element sets: per group ``PLATE_17``, ``ROD_3`` (kind upper-cased, ``_``, id; a
  negative id is written ``M<id>``); per shell thickness ``SHELL_T10``,
  ``SHELL_T12P5`` (the thickness' shortest text, ``.`` -> ``P``), in ascending
  thickness; per material ``MAT_STEEL``;
- node sets: ``PLATE_17_SIDE_k`` (the nodes on side k of plate 17, from its corner
  k to corner k + 1 in the input's order), ``PLATE_17_BOUNDARY`` (all its sides),
  ``ROD_3_NODES``, ``LINE_5`` (the nodes along imprint line 5), ``POINT_126``
  (response point 126);
- surfaces ``SURF_PLATE_17``: the positive (normal) side of plate 17's shells
  (``*DSLOAD`` with ``P`` > 0 pushes against the normal);
- one ``*MATERIAL`` per material used (``*ELASTIC``, ``*DENSITY``);
- ``*SHELL SECTION`` per thickness elset (per thickness and material, ``SHELL_T10_STEEL``,
  where one thickness has several materials);
- ``*BEAM SECTION, SECTION=RECT`` per rod (split by direction, offset and flange side
  where they vary along it: ``ROD_3_N1``, ``ROD_3_N2``...), with n1 = the web's direction
  (along the attached plate's normal, to the side the web stands on) and ``OFFSET1`` /
  ``OFFSET2`` placing each rectangle where it stands above the plate's face. A flat bar
  is one rectangle; an angle, tee or bulb is its web (``ROD_3_WEB``, the rod's own B31
  elements) and its flange (``ROD_3_FLANGE``: a second B31 element on the same nodes
  per beam, numbered after every rod's own beams), so CalculiX gets the profile's
  area, inertias and torsion (CalculiX's B31 knows no other shape with offsets).

Data lines hold at most 16 entries and are far shorter than 256 characters;
numbers have at most 20 characters (CalculiX reads 20-character fields).
"""
from __future__ import annotations

import os

import numpy as np

from ..mesh import ShellMesh
from ..sections import Profile, rectangles, section_properties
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

FORMAT = "inp"
SUFFIXES = (".inp",)

PER_LINE = 16

SETS_HELP = """\
** Sets (names from the dictionary's ids; docs/decks.md):
**   elements  PLATE_<id>, ROD_<id>, SHELL_T<thickness>, MAT_<material>
**   nodes     PLATE_<id>_SIDE_<k> (side k: corner k to corner k+1 as the input lists them),
**             PLATE_<id>_BOUNDARY, ROD_<id>_NODES, LINE_<id>, POINT_<id>
**   surfaces  SURF_PLATE_<id>: the shells' normal side (*DSLOAD P > 0 pushes against the normal)
** Normals agree across every sheet of coplanar plates; beams stand on their plate's face
** (n1 = web direction, OFFSET1 = centroid above the plate's face).
"""


def _r(x: float) -> str:
    return real(x, 20)


def _id_lines(ids) -> str:
    ids = np.asarray(ids, dtype=np.int64).tolist()
    if not ids:
        return ""
    full, part = divmod(len(ids), PER_LINE)
    lines = [", ".join(["%d"] * PER_LINE)] * full + ([", ".join(["%d"] * part)] if part else [])
    return ("\n".join(lines) + "\n") % tuple(ids)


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
    beam_section: tuple[float, float] | None = None,
    heading: str | None = None,
) -> None:
    """Write `mesh` to `path` as an Abaqus/CalculiX model (see the module doc).
    `beam_section` = (height, width) overrides every rod's profile with that flat bar."""
    check(mesh)
    nodes = np.asarray(mesh.nodes, dtype=np.float64)
    quads, trias, beams = int_array(mesh.quads, 4), int_array(mesh.trias, 3), int_array(mesh.beams, 2)
    nq, nt, nb = len(quads), len(trias), len(beams)
    thick = shell_thickness(mesh)
    orient = beam_orientations(mesh)
    plate_offset = beam_plate_offsets(mesh)
    if beam_section is not None:
        h, b = (float(v) for v in beam_section)
        if not (h > 0 and b > 0):
            raise ValueError(f"beam section must have positive sizes, got {beam_section}")
    sets = collect(mesh)
    materials = used_materials(mesh)
    el_material = element_materials(mesh)
    flange_dir = beam_flanges(mesh, orient)
    directions = _directions(nodes, beams)

    elsets: list[tuple[str, list[int]]] = []
    nsets: list[tuple[str, list[int]]] = []
    surfaces: list[str] = []
    beam_sections: list[tuple[str, str, float, float, np.ndarray, float, float, str]] = []
    """(elset, material, depth, width, n1, OFFSET1, OFFSET2, comment)."""
    extra_beams: list[tuple[int, int]] = []
    """Node pairs (0-based) of the flange beams, numbered after every rod's own beams."""
    first_extra = nq + nt + nb + 1
    for c in sets:
        name = set_name(c.kind, c.id)
        members = [i + 1 for i in c.quads] + [nq + i + 1 for i in c.trias] + [nq + nt + i + 1 for i in c.beams]
        if c.kind == "plate" and (c.quads or c.trias):
            surfaces.append(name)
        if c.beams:
            group = mesh.groups[int(np.asarray(mesh.beam_group)[c.beams[0]])]
            parts, note, (y_c, z_c) = _parts(group_profile(group), beam_section)
            classes: dict[tuple, list[int]] = {}
            across = np.cross(directions[c.beams], orient[c.beams])  # the same numbers as beam by beam
            rounded = (np.round(orient[c.beams], 6) + 0.0).tolist()
            for k, i in enumerate(c.beams):
                key = tuple(rounded[k]) + (
                    round(float(plate_offset[i]), 6), 1 if float(flange_dir[i] @ across[k]) >= 0 else -1)
                classes.setdefault(key, []).append(i)
            material = material_set_name(group.material)
            for k, (key, idx) in enumerate(classes.items(), start=1):
                base = name if len(classes) == 1 else f"{name}_N{k}"
                lifted = key[-2] > 0
                for p, (label, depth, width, y_mid, z_mid) in enumerate(parts):
                    if p == 0:
                        ids = [nq + nt + i + 1 for i in idx]
                    else:
                        ids = list(range(first_extra + len(extra_beams), first_extra + len(extra_beams) + len(idx)))
                        extra_beams += [tuple(beams[i]) for i in idx]
                        members += ids
                        el_material += [group.material] * len(ids)
                    section_set = base if len(parts) == 1 else f"{base}_{label}"
                    if section_set != name:
                        elsets.append((section_set, ids))
                    # CalculiX puts a section's centre at node - OFFSET1 depth n1 - OFFSET2 width n2
                    # (a pillar, on no plate: its centroid on the nodes)
                    lift = float(plate_offset[idx[0]]) + y_mid if lifted else y_mid - y_c
                    aside = z_mid if lifted else z_mid - z_c
                    beam_sections.append((section_set, material, depth, width, orient[idx[0]], -lift / depth,
                                          -key[-1] * aside / width, note))
            nsets.append((f"{name}_NODES", sorted({int(n) + 1 for n in beams[c.beams].ravel().tolist()})))
        if members:
            elsets.append((name, sorted(members)))
        if c.point_node is not None:
            nsets.append((name, [c.point_node + 1]))
        if c.line_edges:
            line_nodes = np.unique(np.concatenate([e.ravel() for e in c.line_edges])) + 1
            nsets.append((name, line_nodes.tolist()))
    nsets += [(name, [n + 1 for n in ids]) for name, ids in plate_side_sets(mesh)]

    shell_sets = []
    shell_material = el_material[: nq + nt]
    for t in sorted(set(thick.tolist())):
        members = np.flatnonzero(thick == t)
        names = sorted({shell_material[i] for i in members.tolist()})
        for m in names:
            ids = [i + 1 for i in members.tolist() if shell_material[i] == m]
            label = thickness_set_name(t) if len(names) == 1 else f"{thickness_set_name(t)}_{material_set_name(m)[4:]}"
            shell_sets.append((label, t, material_set_name(m), ids))
        if len(names) > 1:
            elsets.append((thickness_set_name(t), (members + 1).tolist()))
    for m in materials:
        ids = [i + 1 for i, name in enumerate(el_material) if name == m.name]
        elsets.append((material_set_name(m.name), ids))

    with atomic_open(path) as f:
        w = f.write
        w("*HEADING\n")
        n_b31 = nb + len(extra_beams)
        w((heading or f"{TOOL}: {len(nodes)} nodes, {nq} S4, {nt} S3, {n_b31} B31").replace("\n", " ")[:200] + "\n")
        w(f"** written by {TOOL}; units N, mm, t, s; no *STEP: append one\n")
        w(SETS_HELP)
        if len(nodes):
            w("*NODE, NSET=NALL\n")
            write_real_rows(w, nodes, "%d, %s, %s, %s\n", width=20, numbers=np.arange(1, len(nodes) + 1),
                            reprs=shared_reprs(nodes))
        for etype, conn, first in (("S4", quads, 1), ("S3", trias, nq + 1), ("B31", beams, nq + nt + 1)):
            if len(conn) == 0:
                continue
            w(f"*ELEMENT, TYPE={etype}\n")
            write_table(w, [np.arange(first, first + len(conn)), *(conn + 1).T],
                        ", ".join(["%d"] * (1 + conn.shape[1])) + "\n")
        if extra_beams:
            w("** the flanges of the rods' angles, tees and bulbs: beams on the same nodes\n")
            w("*ELEMENT, TYPE=B31\n")
            w("".join(f"{first_extra + k}, {a + 1}, {b + 1}\n" for k, (a, b) in enumerate(extra_beams)))
        for name, ids in elsets:
            w(f"*ELSET, ELSET={name}\n")
            w(_id_lines(ids))
        for name, _, _, ids in shell_sets:
            if not any(e == name for e, _ in elsets):
                w(f"*ELSET, ELSET={name}\n")
                w(_id_lines(ids))
        for name, ids in nsets:
            w(f"*NSET, NSET={name}\n")
            w(_id_lines(ids))
        for name in surfaces:
            w(f"*SURFACE, NAME=SURF_{name}, TYPE=ELEMENT\n{name}, SPOS\n")
        for m in materials:
            w(f"*MATERIAL, NAME={material_set_name(m.name)[4:]}\n")
            if m.yield_stress is not None:
                w(f"** yield stress {_r(m.yield_stress)}\n")
            w(f"*ELASTIC\n{_r(m.E)}, {_r(m.nu)}\n")
            w(f"*DENSITY\n{_r(m.rho)}\n")
        for name, t, material, _ in shell_sets:
            w(f"*SHELL SECTION, ELSET={name}, MATERIAL={material[4:]}\n{_r(t)}\n")
        for name, material, depth, width, n1, offset1, offset2, note in beam_sections:
            w(f"** {name}: {note}\n")
            offsets = (f", OFFSET1={_r(offset1)}" if offset1 else "") + (f", OFFSET2={_r(offset2)}" if offset2 else "")
            w(f"*BEAM SECTION, ELSET={name}, MATERIAL={material[4:]}, SECTION=RECT{offsets}\n")
            w(f"{_r(depth)}, {_r(width)}\n")
            w(", ".join(_r(v) for v in n1) + "\n")


def _directions(nodes: np.ndarray, beams: np.ndarray) -> np.ndarray:
    d = nodes[beams[:, 1]] - nodes[beams[:, 0]] if len(beams) else np.zeros((0, 3))
    return d / np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]


def _parts(profile: Profile, beam_section):
    """The rectangles a rod is written as: (label, depth along n1, width, centre's height above
    the plate's face, centre's offset towards the flange); the comment naming the profile; its
    centroid (height, offset towards the flange)."""
    if beam_section is not None:
        h, b = (float(v) for v in beam_section)
        return [("WEB", h, b, h / 2.0, 0.0)], f"flat bar {_r(h)} x {_r(b)} (writer option)", (h / 2.0, 0.0)
    props = section_properties(profile)
    rects = rectangles(profile)
    labels = ["WEB", "FLANGE"]
    parts = [(labels[k], y1 - y0, z1 - z0, (y0 + y1) / 2.0, (z0 + z1) / 2.0)
             for k, (z0, z1, y0, y1) in enumerate(rects)]
    note = (f"{profile.label()}: A {props.A:.7g}, Iyy {props.Iyy:.7g}, Izz {props.Izz:.7g}, Iyz {props.Iyz:.7g}, "
            f"J {props.J:.7g}, centroid {props.y_c:.7g} above the plate, {props.z_c:.7g} towards the flange")
    if len(parts) > 1:
        note += "; as its web and flange, two beams on the same nodes"
    return parts, note, (props.y_c, props.z_c)

