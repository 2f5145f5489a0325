"""VTK unstructured grid (.vtu) writer, through meshio.

Cells, in element-number order: quads (``quad``), trias (``triangle``), beams
(``line``) and, if there are any, imprint-line edges (``line``, geometric
markers only).

Cell data (every field is described, with its units and its values on beams and
line edges, in docs/vtu-fields.md): ``element_id``, ``source_id``, ``kind``,
``thickness``, ``material``, and the per-element quality of `metrics.elements`:
``eta``, ``aspect_ratio``, ``min_angle``, ``max_angle``, ``warp``, ``violations``
(a bit field, `metrics.elements.RULE_BITS`). Measures that do not apply to an
element (eta of a triangle, any measure of a beam) are -1.

Point data: ``point_id`` (int), the response point id of a node, -1 elsewhere
(the smallest id if several points share a node).
"""
from __future__ import annotations

import os

import numpy as np

from ..mesh import ShellMesh
from ._common import atomic_path, check, int_array, line_edge_arrays, shell_thickness

FORMAT = "vtu"
SUFFIXES = (".vtu",)

KIND_CODE = {"plate": 0, "rod": 1, "line": 2}
OTHER_KIND = 3
UNDEFINED = -1.0
"""A measure's value on an element it does not apply to (eta of a triangle, angles of a beam)."""
FLOAT_FIELDS = ("eta", "aspect_ratio", "min_angle", "max_angle", "warp", "thickness")
INT_FIELDS = ("element_id", "source_id", "kind", "material", "violations")


def quad_eta(nodes: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """(Q,) quality eta of each quad: the scorer's own (`metrics.quad_eta`), so that the
    field a viewer colours by is the figure the report averages."""
    from metrics import quad_eta as scored_eta

    quads = int_array(quads, 4)
    if len(quads) == 0:
        return np.zeros(0)
    return scored_eta(np.asarray(nodes, dtype=np.float64), quads)


def material_codes(groups) -> tuple[np.ndarray, list[str]]:
    """(codes per group, names): 0 for a group without a material (the default steel of
    every writer), else 1.. by the material's name in sorted order (`names[code - 1]`).
    Every group made by `mesher.build` names its material (the default "steel" unless
    the dictionary names another); 0 is for groups that carry none."""
    def name_of(g):
        material = getattr(g, "material", None)
        return None if material is None else str(material)

    names = sorted({n for n in map(name_of, groups) if n is not None})
    code = {n: k + 1 for k, n in enumerate(names)}
    return np.array([code.get(name_of(g), 0) for g in groups], dtype=np.int64), names


def shell_quality(mesh: ShellMesh) -> dict[str, np.ndarray]:
    """`metrics.elements.element_quality` of the mesh's shells (quads, then trias)."""
    from metrics.elements import element_quality

    return element_quality(np.asarray(mesh.nodes, dtype=np.float64), int_array(mesh.quads, 4),
                           int_array(mesh.trias, 3))


def to_meshio(mesh: ShellMesh, quality: dict | None = None) -> "meshio.Mesh":
    """The meshio.Mesh that `write` writes (meshio is loaded here, by the one writer that
    needs it); `quality`: `shell_quality(mesh)` or `element_quality` with the triangles
    on webs marked (report.html's: its bit, which the VTU does not carry, is cleared),
    when the caller has it already."""
    import meshio
    from metrics.elements import BIT

    check(mesh)
    nodes = np.asarray(mesh.nodes, dtype=np.float64)
    quads, trias, beams = int_array(mesh.quads, 4), int_array(mesh.trias, 3), int_array(mesh.beams, 2)
    nq, nt, nb = len(quads), len(trias), len(beams)
    gid = np.array([g.id for g in mesh.groups], dtype=np.int64)
    gkind = np.array([KIND_CODE.get(g.kind, OTHER_KIND) for g in mesh.groups], dtype=np.int64)
    gmaterial, _ = material_codes(mesh.groups)
    thick = shell_thickness(mesh)
    if quality is None:
        quality = shell_quality(mesh)
    else:
        quality = dict(quality, violations=np.asarray(quality["violations"]) & np.uint8(~BIT["tria_on_web"] & 0xFF))

    def measure(key: str) -> np.ndarray:
        values = np.asarray(quality[key], dtype=np.float64).copy()
        values[~np.isfinite(values)] = UNDEFINED if key == "eta" else np.inf
        return values

    shell = {
        "eta": measure("eta"), "aspect_ratio": measure("aspect_ratio"), "min_angle": measure("min_angle_deg"),
        "max_angle": measure("max_angle_deg"), "warp": measure("warp_deg"),
        "violations": quality["violations"].astype(np.int64),
    }
    cells, data = [], {k: [] for k in INT_FIELDS + FLOAT_FIELDS}

    def block(ctype, conn, first, sid, kind, material, t, shells=None):
        m = len(conn)
        if m == 0:
            return
        cells.append(meshio.CellBlock(ctype, conn))
        data["element_id"].append(first + np.arange(m, dtype=np.int64))
        data["source_id"].append(np.asarray(sid, dtype=np.int64))
        data["kind"].append(np.asarray(kind, dtype=np.int64))
        data["material"].append(np.asarray(material, dtype=np.int64))
        data["thickness"].append(np.asarray(t, dtype=np.float64))
        for key in ("eta", "aspect_ratio", "min_angle", "max_angle", "warp"):
            data[key].append(shell[key][shells] if shells is not None else np.full(m, UNDEFINED))
        data["violations"].append(shell["violations"][shells] if shells is not None else np.zeros(m, dtype=np.int64))

    qg = np.asarray(mesh.quad_group, dtype=np.int64)
    tg = np.asarray(mesh.tria_group, dtype=np.int64)
    bg = np.asarray(mesh.beam_group, dtype=np.int64)
    block("quad", quads, 1, gid[qg] if nq else [], gkind[qg] if nq else [], gmaterial[qg] if nq else [],
          thick[:nq], slice(0, nq))
    block("triangle", trias, nq + 1, gid[tg] if nt else [], gkind[tg] if nt else [], gmaterial[tg] if nt else [],
          thick[nq:], slice(nq, nq + nt))
    block("line", beams, nq + nt + 1, gid[bg] if nb else [], gkind[bg] if nb else [], gmaterial[bg] if nb else [],
          np.zeros(nb))
    lines = line_edge_arrays(mesh)
    if lines:
        conn = np.concatenate([e for _, e in lines])
        sid = np.concatenate([np.full(len(e), lid, dtype=np.int64) for lid, e in lines])
        m = len(conn)
        block("line", conn, nq + nt + nb + 1, sid, np.full(m, KIND_CODE["line"]), np.zeros(m, dtype=np.int64),
              np.zeros(m))

    point_id = np.full(len(nodes), -1, dtype=np.int64)
    for pid in sorted(mesh.point_nodes, reverse=True):
        point_id[int(mesh.point_nodes[pid])] = pid
    return meshio.Mesh(nodes, cells, point_data={"point_id": point_id}, cell_data=data if cells else {})


def write(mesh: ShellMesh, path: str | os.PathLike, binary: bool = True, compression: str | None = "zlib",
          quality: dict | None = None) -> None:
    """Write `mesh` to `path` as VTU (meshio's writer; `binary` and `compression`
    are passed to it; `quality` as `to_meshio` takes it)."""
    import meshio

    m = to_meshio(mesh, quality)
    with atomic_path(path) as tmp:
        meshio.write(tmp, m, file_format="vtu", binary=binary, compression=compression)
