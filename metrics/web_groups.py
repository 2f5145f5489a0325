"""Which shell elements of a meshio mesh are on which web, and where that came from.

Group names per element: gmsh physical names (`plate:17` as shipcad writes them; the
tag when a tag has no name), shipcad's vtu `source_id` with `kind` (0 plate, 1 rod,
2 line: `plate:17`), Abaqus element sets (`PLATE_17` read as `plate:17`, `PLATE_M3`
as `plate:-3`; other set names as they are), else a `--group-key` cell field's values.
(A Nastran deck as shipcad writes it groups shells by thickness only: no webs.)

Webs, in this order of precedence:
1. `WebSelection.groups`: {group name: web}, several groups may be one web (a
   manifest's web strips, whose plates are each web's own or, for a legacy web, one
   plate per strip);
2. `WebSelection.names`: group names (or plate ids) that are each one web;
3. else every group whose name starts with "web" (`web:5`, `WEB_5`), as another tool
   may name them.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import meshio
import numpy as np

SOURCE_KINDS = {0: "plate", 1: "rod", 2: "line"}
WEB_NAME = re.compile(r"^web(?![a-z])", re.IGNORECASE)
SET_NAME = re.compile(r"^([A-Za-z]+)_(M?)(\d+)$")


@dataclass(frozen=True)
class WebSelection:
    """What the caller knows about the webs (see the module docstring)."""
    groups: dict | None = None
    names: tuple | None = None
    rule: int = 4
    source: str = ""


class GroupTable:
    """Group names, each numbered once, in the order first met."""

    def __init__(self):
        self.names: list[str] = []
        self._number: dict[str, int] = {}

    def numbers(self, names) -> np.ndarray:
        out = np.empty(len(names), dtype=np.int64)
        for i, name in enumerate(names):
            if name not in self._number:
                self._number[name] = len(self.names)
                self.names.append(name)
            out[i] = self._number[name]
        return out


class BlockGroups:
    """Group numbers (into one `GroupTable`) of each cell block's cells; `of(block, n)`
    is None when the mesh names no groups. Name lookups are built once per mesh."""

    def __init__(self, mesh: meshio.Mesh, group_key: str | None = None):
        self.mesh, self.group_key, self.table = mesh, group_key, GroupTable()
        named: dict[int, dict[int, str]] = {}
        for name, tag_dim in (mesh.field_data or {}).items():
            if len(tag_dim) >= 2:
                named.setdefault(int(tag_dim[1]), {})[int(tag_dim[0])] = str(name)
        self.physical_names = named

    def of(self, block: int, n: int) -> np.ndarray | None:
        mesh, data = self.mesh, self.mesh.cell_data
        if "gmsh:physical" in data:
            named = self.physical_names.get(mesh.cells[block].dim, {})
            tags = _column(data["gmsh:physical"][block], n)
            return _by_value(tags, lambda t: named.get(int(t), str(int(t))), self.table)
        if "source_id" in data:
            return self._source_ids(block, n)
        if mesh.cell_sets:
            return _from_cell_sets(mesh, block, n, self.table)
        if self.group_key is not None and self.group_key in data:
            return _by_value(_column(data[self.group_key][block], n), _plain_str, self.table)
        return None

    def _source_ids(self, block: int, n: int) -> np.ndarray:
        data = self.mesh.cell_data
        if not n:
            return np.zeros(0, np.int64)
        ids = _column(data["source_id"][block], n).astype(np.int64)
        kinds = _column(data["kind"][block], n).astype(np.int64) if "kind" in data else np.zeros(n, np.int64)
        uniq, inverse = np.unique(np.column_stack([kinds, ids]), axis=0, return_inverse=True)
        names = [f"{SOURCE_KINDS[int(k)]}:{int(i)}" if int(k) in SOURCE_KINDS else str(int(i)) for k, i in uniq]
        return self.table.numbers(names)[np.asarray(inverse).reshape(-1)]


def _from_cell_sets(mesh: meshio.Mesh, block: int, n: int, table: GroupTable) -> np.ndarray:
    """Each cell's first element set holding it, the sets naming one entity (`PLATE_17`) before
    the others (`MAT_STEEL`, `SHELL_T10`: every cell is in one of those too), each kind by name;
    -1 for none."""
    out = np.full(n, -1, dtype=np.int64)
    for name in sorted(mesh.cell_sets, key=lambda name: (SET_NAME.match(name) is None, name)):
        members = mesh.cell_sets[name]
        if block >= len(members) or members[block] is None or not len(members[block]):
            continue
        idx = np.asarray(members[block], dtype=np.int64)
        idx = idx[(idx >= 0) & (idx < n)]
        free = idx[out[idx] == -1]
        if len(free):
            out[free] = table.numbers([_set_group_name(name)])[0]
    return out


def _set_group_name(name: str) -> str:
    m = SET_NAME.match(name)
    if not m:
        return name
    kind, minus, number = m.groups()
    return f"{kind.lower()}:{'-' if minus else ''}{number}"


def _column(values, n: int) -> np.ndarray:
    arr = np.asarray(values)
    return arr.reshape(n, -1)[:, 0] if n else np.zeros(0, arr.dtype if arr.size else np.int64)


def _by_value(values: np.ndarray, name_of, table: GroupTable) -> np.ndarray:
    if not len(values):
        return np.zeros(0, np.int64)
    uniq, inverse = np.unique(values, return_inverse=True)
    return table.numbers([name_of(v) for v in uniq])[np.asarray(inverse).reshape(-1)]


def _plain_str(v) -> str:
    v = v.item() if isinstance(v, np.generic) else v
    return str(int(v)) if isinstance(v, float) and v.is_integer() else str(v)


def web_numbers(table: GroupTable, selection: WebSelection | None):
    """(web number per group number (-1: no web), web names, source, warnings)."""
    selection = selection or WebSelection()
    names = table.names
    warnings: list[str] = []
    if selection.groups is not None:
        web_of_group = [selection.groups.get(name) for name in names]
        source = selection.source or "the given groups"
        missing = sorted({str(w) for w in selection.groups.values()} - {str(w) for w in web_of_group if w is not None})
        if missing:
            warnings.append(f"{len(missing)} web(s) of {source} have no elements in the mesh: "
                            f"{', '.join(missing[:10])}{' ...' if len(missing) > 10 else ''}")
    elif selection.names:
        wanted = {str(w) for w in selection.names}
        wanted_plates = {f"plate:{w}" for w in wanted}
        web_of_group = [name if (name in wanted or name in wanted_plates) else None for name in names]
        source = selection.source or "the given web groups"
        found = {n for n in web_of_group if n is not None}
        missing = sorted(w for w in wanted if w not in found and f"plate:{w}" not in found)
        if missing:
            warnings.append(f"web group(s) not in the mesh: {', '.join(missing[:10])}")
    else:
        web_of_group = [name if WEB_NAME.match(name) else None for name in names]
        source = "group names starting with 'web'" if any(w is not None for w in web_of_group) else \
            "none: no group is named web*; give --manifest or --webs"
    webs = sorted({w for w in web_of_group if w is not None}, key=_web_order)
    number = {w: i for i, w in enumerate(webs)}
    lookup = np.array([number[w] if w is not None else -1 for w in web_of_group] + [-1], dtype=np.int64)
    return lookup, [w for w in webs], source, warnings


def _web_order(w):
    return (0, w, "") if isinstance(w, int) else (1, 0, str(w))
