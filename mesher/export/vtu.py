"""VTK unstructured grid (.vtu) writer: VTK's XML format, binary, zlib-compressed.

The file is laid out as meshio writes it (the same elements, attributes and arrays;
meshio reads it back, `tests/test_export.py`), written here: its blocks of 32 KiB are
compressed at zlib's fastest level (`COMPRESSION_LEVEL`), several at once on the cores
a run leaves free at its end (zlib lets go of the GIL). meshio's writer compresses them
one at a time at level 6: 1.4 s of the 30 x 30 grid's 94 MB against 0.3 s, for a file
11% larger. ASCII (`binary=False`) and other compressions are meshio's.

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
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..mesh import ShellMesh
from ._common import TOOL, atomic_path, check, int_array, line_edge_arrays, shell_thickness

if TYPE_CHECKING:
    import meshio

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


def vtu_arrays(mesh: ShellMesh, quality: dict | None = None) -> "VtuArrays":
    """What the file holds (`VtuArrays`); `quality`: `shell_quality(mesh)` or
    `element_quality` with the triangles on webs marked (report.html's: its bit, which
    the VTU does not carry, is cleared), when the caller has it already."""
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
        cells.append((ctype, conn))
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
    return VtuArrays(nodes, cells, {"point_id": point_id}, data if cells else {})


@dataclass
class VtuArrays:
    """The file's contents: the points, the cell blocks ((meshio's cell type, connectivity)
    in element-number order), the point data and the cell data (per field, one array per
    block)."""

    points: np.ndarray
    cells: list[tuple[str, np.ndarray]]
    point_data: dict[str, np.ndarray]
    cell_data: dict[str, list[np.ndarray]]


def to_meshio(mesh: ShellMesh, quality: dict | None = None) -> "meshio.Mesh":
    """`vtu_arrays` as a meshio.Mesh (meshio loaded here, for the files meshio writes)."""
    import meshio

    arrays = vtu_arrays(mesh, quality)
    return meshio.Mesh(arrays.points, [meshio.CellBlock(t, c) for t, c in arrays.cells],
                       point_data=arrays.point_data, cell_data=arrays.cell_data)


def write(mesh: ShellMesh, path: str | os.PathLike, binary: bool = True, compression: str | None = "zlib",
          quality: dict | None = None) -> None:
    """Write `mesh` to `path` as VTU; `quality` as `vtu_arrays` takes it. Binary and zlib
    (the default): this module's writer; otherwise meshio's, given `binary` and
    `compression`."""
    if not (binary and compression == "zlib"):
        import meshio

        m = to_meshio(mesh, quality)
        with atomic_path(path) as tmp:
            meshio.write(tmp, m, file_format="vtu", binary=binary, compression=compression)
        return
    arrays = vtu_arrays(mesh, quality)
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="ascii", newline="\n") as out:
            _write_xml(out, arrays)


BLOCK_BYTES = 32768
"""The uncompressed size of a compressed block (meshio's and VTK's)."""
COMPRESSION_LEVEL = 1
"""zlib's level: its fastest (see the module's docstring)."""
PARALLEL_FROM_BYTES = 1 << 20
"""An array this large has its blocks compressed by several threads."""

_VTK_CELL_TYPES = {"quad": 9, "triangle": 5, "line": 3}
_VTK_ARRAY_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.int64): "Int64"}


def _write_xml(out, arrays: VtuArrays) -> None:
    cells = arrays.cells
    out.write('<?xml version="1.0"?>\n')
    out.write(f'<VTKFile type="UnstructuredGrid" version="0.1" byte_order="{_byte_order()}" '
              'compressor="vtkZLibDataCompressor">\n')
    out.write(f"<!--This file was written by {TOOL}-->\n")
    out.write("<UnstructuredGrid>\n")
    out.write(f'<Piece NumberOfPoints="{len(arrays.points)}" NumberOfCells="{sum(len(c) for _, c in cells)}">\n')
    with _Compressor() as compress:
        out.write("<Points>\n")
        _data_array(out, compress, "Points", arrays.points)
        out.write("</Points>\n")
        if cells:
            connectivity = np.concatenate([np.asarray(c, dtype=np.int64).ravel() for _, c in cells])
            offsets = np.cumsum(np.concatenate([np.full(len(c), c.shape[1], dtype=np.int64) for _, c in cells]))
            types = np.concatenate([np.full(len(c), _VTK_CELL_TYPES[t], dtype=np.int64) for t, c in cells])
            out.write("<Cells>\n")
            for name, values in (("connectivity", connectivity), ("offsets", offsets), ("types", types)):
                _data_array(out, compress, name, values)
            out.write("</Cells>\n")
        for section, data in (("PointData", arrays.point_data), ("CellData", arrays.cell_data)):
            if not data:
                continue
            out.write(f"<{section}>\n")
            for name, values in data.items():
                _data_array(out, compress, name, values if section == "PointData" else np.concatenate(values))
            out.write(f"</{section}>\n")
    out.write("</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")


def _byte_order() -> str:
    import sys

    return "LittleEndian" if sys.byteorder == "little" else "BigEndian"


def _data_array(out, compress, name: str, values: np.ndarray) -> None:
    """One DataArray: a header of UInt32 (blocks, block size, last block's size, each
    block's compressed size) and the compressed blocks, each part in base64."""
    import base64

    values = np.ascontiguousarray(values)
    kind = _VTK_ARRAY_TYPES[values.dtype]
    components = f' NumberOfComponents="{values.shape[1]}"' if values.ndim == 2 else ""
    raw = values.tobytes()
    n_blocks = -(-len(raw) // BLOCK_BYTES)
    blocks = compress([raw[k:k + BLOCK_BYTES] for k in range(0, len(raw), BLOCK_BYTES)], len(raw))
    header = np.array([n_blocks, BLOCK_BYTES, len(raw) - (n_blocks - 1) * BLOCK_BYTES] + [len(b) for b in blocks],
                      dtype=np.uint32)
    out.write(f'<DataArray type="{kind}" Name="{name}"{components} format="binary">\n')
    out.write(base64.b64encode(header.tobytes()).decode())
    out.write(base64.b64encode(b"".join(blocks)).decode())
    out.write("\n</DataArray>\n")


class _Compressor:
    """`compress(blocks, size)`: the blocks zlib-compressed, in order; by a pool of threads
    (one per core this process may use, at most 4) for arrays of `PARALLEL_FROM_BYTES` or
    more, the same bytes as one at a time."""

    def __enter__(self):
        self._pool = None
        return self

    def __call__(self, blocks: list[bytes], size: int) -> list[bytes]:
        import zlib

        if size < PARALLEL_FROM_BYTES or len(blocks) < 2:
            return [zlib.compress(b, COMPRESSION_LEVEL) for b in blocks]
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max(1, min(4, len(os.sched_getaffinity(0)))), "vtu-zlib")
        return list(self._pool.map(lambda b: zlib.compress(b, COMPRESSION_LEVEL), blocks))

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown()
