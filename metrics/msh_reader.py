"""A reader for gmsh MSH 4.1 ASCII files that grows linearly with the file.

meshio's reader fills a cell set per physical name for every entity block, which is
quadratic in the number of groups: a file with one entity per plate (as shipcad writes
them) of the 30 x 30 grid, 3,800 groups, took 52 s to read, 42 s of them there. This
reader returns the same `meshio.Mesh` (points in file order, one cell block per
entity block, `gmsh:physical` / `gmsh:geometrical` cell data, `field_data` of the
physical names) without the cell sets; `read` returns None for anything it does not
handle (binary, another version, element types other than points, 2-node lines,
3-node triangles and 4-node quads, or entities bounded by others), and the caller
falls back to meshio.
"""
from __future__ import annotations

import shlex

import meshio
import numpy as np

CELL_TYPES = {15: ("vertex", 1), 1: ("line", 2), 2: ("triangle", 3), 3: ("quad", 4)}


class _Unsupported(Exception):
    pass


def read(path) -> meshio.Mesh | None:
    """The mesh of an MSH 4.1 ASCII file, or None when this reader does not handle it."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
            if not head.startswith(b"$MeshFormat"):
                return None
            lines = (head + fh.read()).decode("ascii").splitlines()
        return _parse(lines)
    except (OSError, _Unsupported, ValueError, IndexError, KeyError):
        return None  # UnicodeDecodeError is a ValueError


def _sections(lines: list[str]) -> dict[str, tuple[int, int]]:
    """{name: (first line, end line)} of each $Name ... $EndName section."""
    out, start, name = {}, None, None
    for i, line in enumerate(lines):
        if line.startswith("$End"):
            if name is not None:
                out[name] = (start, i)
            name = None
        elif line.startswith("$"):
            name, start = line[1:].strip(), i + 1
    return out


def _parse(lines: list[str]) -> meshio.Mesh:
    sections = _sections(lines)
    a, _ = sections["MeshFormat"]
    version, is_binary, _ = lines[a].split()
    if version != "4.1" or is_binary != "0":
        raise _Unsupported(version)
    field_data = _physical_names(lines, sections.get("PhysicalNames"))
    physical = _entity_physicals(lines, sections["Entities"])
    points, tags = _nodes(lines, sections["Nodes"])
    cells, cell_physical, cell_entity = _elements(lines, sections["Elements"], tags, physical)
    cell_data = {"gmsh:geometrical": cell_entity}
    if all(p is not None for p in cell_physical) and cell_physical:
        cell_data = {"gmsh:physical": cell_physical, **cell_data}
    elif any(p is not None for p in cell_physical):
        raise _Unsupported("some entities have physical groups, some do not")
    return meshio.Mesh(points, cells, cell_data=cell_data, field_data=field_data)


def _physical_names(lines, span) -> dict:
    if span is None:
        return {}
    a, b = span
    out = {}
    for line in lines[a + 1:b]:
        dim, tag, name = shlex.split(line)
        out[name] = np.array([int(tag), int(dim)])
    return out


def _entity_physicals(lines, span) -> dict:
    """{(dim, tag): first physical tag or None} of every entity."""
    a, _ = span
    counts = [int(v) for v in lines[a].split()]
    out, i = {}, a + 1
    for dim, n in enumerate(counts):
        for _ in range(n):
            v = lines[i].split()
            i += 1
            at = 4 if dim == 0 else 7  # tag, xyz (points) or a bounding box (others)
            n_phys = int(v[at])
            if dim > 0 and int(v[at + 1 + n_phys]) != 0:
                raise _Unsupported("bounding entities")  # meshio then reads them as cell sets
            out[(dim, int(v[0]))] = int(v[at + 1]) if n_phys else None
    return out


def _numbers(block: list[str], dtype) -> np.ndarray:
    return np.array(" ".join(block).split(), dtype=dtype)


def _nodes(lines, span):
    a, _ = span
    n_blocks, n_nodes, _, _ = (int(v) for v in lines[a].split())
    tags, coords, i = [], [], a + 1
    for _ in range(n_blocks):
        _, _, parametric, n = (int(v) for v in lines[i].split())
        if parametric:
            raise _Unsupported("parametric nodes")
        tags.append(_numbers(lines[i + 1:i + 1 + n], np.int64))
        coords.append(_numbers(lines[i + 1 + n:i + 1 + 2 * n], np.float64).reshape(n, 3))
        i += 1 + 2 * n
    tags = np.concatenate(tags) if tags else np.zeros(0, np.int64)
    points = np.concatenate(coords) if coords else np.zeros((0, 3))
    if len(tags) != n_nodes:
        raise _Unsupported("node count")
    return points, tags


def _elements(lines, span, node_tags, physical):
    a, _ = span
    n_blocks = int(lines[a].split()[0])
    index = np.full(int(node_tags.max()) + 1 if len(node_tags) else 1, -1, dtype=np.int64)
    index[node_tags] = np.arange(len(node_tags))
    cells, cell_physical, cell_entity, i = [], [], [], a + 1
    for _ in range(n_blocks):
        dim, tag, kind, n = (int(v) for v in lines[i].split())
        if kind not in CELL_TYPES:
            raise _Unsupported(f"element type {kind}")
        name, k = CELL_TYPES[kind]
        rows = _numbers(lines[i + 1:i + 1 + n], np.int64).reshape(n, k + 1)
        i += 1 + n
        conn = index[rows[:, 1:]]
        if (conn < 0).any():
            raise _Unsupported("an element names a node the file does not hold")
        cells.append(meshio.CellBlock(name, conn))
        p = physical[(dim, tag)]
        cell_physical.append(None if p is None else np.full(n, p, dtype=int))
        cell_entity.append(np.full(n, tag, dtype=int))
    return cells, cell_physical, cell_entity
