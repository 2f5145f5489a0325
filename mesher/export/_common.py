"""Helpers shared by the writers: atomic output, fixed number formatting, checks,
element numbering, group collection, materials, plate sides and the beams' frames
(web direction, flange side, offset: computed by `mesher.build`, read here).

Numbering used by every writer (1-based, in the order of the arrays):
nodes ``1..N``; elements: quads ``1..Q``, trias ``Q+1..Q+T``, beams
``Q+T+1..Q+T+B``, then (only where a format writes them) imprint-line edges
and response-point elements.
"""
from __future__ import annotations

import functools
import math
import os
import re
import tempfile
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, TextIO

import numpy as np

from ..build import axis_rule_web
from ..mesh import Group, ShellMesh
from ..sections import DEFAULT_PROFILE, Material, Profile

TOOL = "shipcad mesher.export"

KIND_DIM = {"plate": 2, "rod": 1, "line": 1, "point": 0}


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


# --------------------------------------------------------------------------- files
@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary file name in the folder of `path`; on normal exit the
    temporary file is renamed to `path` (atomically, via ``os.replace``); on an
    exception it is removed and nothing appears under `path`."""
    final = Path(path)
    directory = final.parent
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=directory)
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:  # flush the data to disk before the rename
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, final)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


@contextmanager
def atomic_open(path: str | os.PathLike) -> Iterator[TextIO]:
    """Text (ASCII, ``\\n`` line ends) version of `atomic_path`."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="ascii", newline="\n") as fh:
            yield fh


# ------------------------------------------------------------------------- numbers
def _normalise(s: str) -> str:
    """'1e-05' -> '1.0E-5', '3' -> '3.0', '2.5e+20' -> '2.5E+20', '1.2300e-04' ->
    '1.23E-4'. A mantissa always has a digit after its point: numpy's text reader
    (used by meshio) rejects '1.E-5'. (String methods, not a regular expression: the
    decks format every coordinate through here.)"""
    mant, e, exp = s.partition("e")
    if not e:
        mant, e, exp = s.partition("E")
    if "." not in mant:
        mant += "."
    elif e:
        mant = mant.rstrip("0")
    if mant[-1] == ".":
        mant += "0"
    if not e:
        return mant
    sign = exp[0] if exp[:1] in ("+", "-") else ""
    return f"{mant}E{sign or '+'}{exp[len(sign):].lstrip('0') or '0'}"


@functools.lru_cache(maxsize=1 << 16)
def _real_cached(x: float, width: int | None) -> str:
    return _real(x, width)


def real(x: float, width: int | None = None) -> str:
    """See `_real`; memoised, since ship structures repeat coordinates a lot."""
    return _real_cached(float(x), width)


def _real(x: float, width: int | None = None) -> str:
    """Deterministic text for a real number, always with a decimal point.

    Without `width`: the shortest text that reads back to the same float64
    (Python's repr). With `width`: the most precise text of at most `width`
    characters (fixed or exponent form; '12345678.' without the trailing zero
    when only that fits)."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write a non-finite number: {x!r}")
    if x == 0.0:
        x = 0.0  # no '-0.0'
    s = _normalise(repr(x))
    if width is None or len(s) <= width:
        return s
    # Precisions above width - 1 - sign are not tried: a text that fits has at most that
    # many significant digits, so rounding to more digits and rounding to that many give
    # the same number, hence the same candidates (tests/test_export.py checks this
    # against trying every precision from 17 down).
    for p in range(max(1, min(17, width - 1 - (x < 0))), 0, -1):
        cands = [_normalise(f"{x:.{p}g}"), _normalise(f"{x:.{max(p - 1, 0)}e}")]
        cands += [c[:-1] for c in cands if c.endswith(".0")]
        fits = [c for c in cands if len(c) <= width]
        if fits:
            return min(fits, key=len)
    raise ValueError(f"{x!r} does not fit in {width} characters")


# -------------------------------------------------------------------------- checks
def check(mesh: ShellMesh) -> None:
    """Raise ValueError if the mesh is not consistent enough to be written."""
    nodes = np.asarray(mesh.nodes)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise ValueError(f"nodes must be (N, 3), got {nodes.shape}")
    if not np.all(np.isfinite(nodes)):
        raise ValueError("nodes contain non-finite coordinates")
    n = len(nodes)
    ng = len(mesh.groups)
    for name, conn, width, grp in (
        ("quads", mesh.quads, 4, mesh.quad_group),
        ("trias", mesh.trias, 3, mesh.tria_group),
        ("beams", mesh.beams, 2, mesh.beam_group),
    ):
        conn = np.asarray(conn)
        grp = np.asarray(grp)
        if conn.ndim != 2 or conn.shape[1] != width:
            raise ValueError(f"{name} must be (M, {width}), got {conn.shape}")
        if grp.shape != (len(conn),):
            raise ValueError(f"{name[:-1]}_group must have shape ({len(conn)},), got {grp.shape}")
        if conn.size and (conn.min() < 0 or conn.max() >= n):
            raise ValueError(f"{name} reference nodes outside 0..{n - 1}")
        if grp.size and (grp.min() < 0 or grp.max() >= ng):
            raise ValueError(f"{name[:-1]}_group references groups outside 0..{ng - 1}")
    for pid, node in mesh.point_nodes.items():
        if not 0 <= int(node) < n:
            raise ValueError(f"point:{pid} references node {node} outside 0..{n - 1}")
    for lid, edges in mesh.line_edges.items():
        edges = np.asarray(edges).reshape(-1, 2) if np.size(edges) else np.zeros((0, 2), int)
        if edges.size and (edges.min() < 0 or edges.max() >= n):
            raise ValueError(f"line:{lid} references nodes outside 0..{n - 1}")
    for g in mesh.groups:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", g.kind):
            raise ValueError(f"group kind {g.kind!r} is not a plain identifier")


def int_array(a, width: int) -> np.ndarray:
    a = np.asarray(a, dtype=np.int64)
    return a.reshape(-1, width) if a.size else np.zeros((0, width), dtype=np.int64)


def line_edge_arrays(mesh: ShellMesh) -> list[tuple[int, np.ndarray]]:
    """Imprint lines as (line id, (L, 2) int64 node pairs), sorted by id; empty ones
    left out."""
    out = []
    for lid in sorted(mesh.line_edges):
        e = int_array(mesh.line_edges[lid], 2)
        if len(e):
            out.append((int(lid), e))
    return out


# -------------------------------------------------------------------------- groups
@dataclass
class Collected:
    """One named set of the output (a `Group`, an imprint line or a response point)
    with the 0-based indices of its members."""

    kind: str
    id: int
    quads: list[int] = field(default_factory=list)
    trias: list[int] = field(default_factory=list)
    beams: list[int] = field(default_factory=list)
    line_edges: list[np.ndarray] = field(default_factory=list)
    """(L, 2) node pair arrays of imprint-line edges (line groups only)."""
    line_edge_offset: list[int] = field(default_factory=list)
    """Index of each array's first edge among all written line edges."""
    point_node: int | None = None

    @property
    def name(self) -> str:
        return f"{self.kind}:{self.id}"

    def empty(self) -> bool:
        return not (self.quads or self.trias or self.beams or self.line_edges) and self.point_node is None


def collect(mesh: ShellMesh) -> list[Collected]:
    """The output's named sets, in a fixed order: the mesh's groups in list order
    (groups of the same kind and id merged), then imprint lines and response
    points that have no `Group` of their own (by ascending id). Empty ones are
    left out."""
    by_key: dict[tuple[str, int], Collected] = {}

    def get(kind: str, gid: int) -> Collected:
        key = (kind, int(gid))
        if key not in by_key:
            by_key[key] = Collected(kind, int(gid))
        return by_key[key]

    sets = [get(g.kind, g.id) for g in mesh.groups]
    distinct = list(by_key.values())
    slot = {id(c): k for k, c in enumerate(distinct)}
    set_of_group = np.array([slot[id(c)] for c in sets], dtype=np.int64)
    for attr, gattr in (("quads", "quad_group"), ("trias", "tria_group"), ("beams", "beam_group")):
        groups = np.asarray(getattr(mesh, gattr), dtype=np.int64)
        if not len(groups):
            continue
        owner = set_of_group[groups]
        members = np.argsort(owner, kind="stable")  # each set's elements in ascending order
        ends = np.cumsum(np.bincount(owner, minlength=len(distinct)))
        starts = ends - np.bincount(owner, minlength=len(distinct))
        for k in np.flatnonzero(ends > starts).tolist():
            getattr(distinct[k], attr).extend(members[starts[k]:ends[k]].tolist())
    offset = 0
    for lid, edges in line_edge_arrays(mesh):
        c = get("line", lid)
        c.line_edges.append(edges)
        c.line_edge_offset.append(offset)
        offset += len(edges)
    for pid in sorted(mesh.point_nodes):
        get("point", pid).point_node = int(mesh.point_nodes[pid])
    return [c for c in by_key.values() if not c.empty()]


def set_name(kind: str, gid: int) -> str:
    """A valid Abaqus/CalculiX set name: 'plate', 17 -> 'PLATE_17' (a negative id
    gives 'PLATE_M17')."""
    name = f"{kind.upper()}_{'M' if gid < 0 else ''}{abs(int(gid))}"
    if len(name) > 80:
        raise ValueError(f"set name too long: {name}")
    return name


def shell_thickness(mesh: ShellMesh) -> np.ndarray:
    """(Q + T,) thickness of every shell element (quads first), from its group."""
    of_group = np.full(len(mesh.groups), np.nan)
    used = np.concatenate([np.asarray(mesh.quad_group, dtype=np.int64).ravel(),
                           np.asarray(mesh.tria_group, dtype=np.int64).ravel()])
    for gi in np.unique(used).tolist():  # each group once; the first element's group named when it has none
        g: Group = mesh.groups[gi]
        if g.thickness is not None and math.isfinite(g.thickness) and g.thickness > 0:
            of_group[gi] = float(g.thickness)
    thick = of_group[used]
    bad = np.flatnonzero(np.isnan(thick))
    if len(bad):
        g = mesh.groups[int(used[bad[0]])]
        raise ValueError(f"shell group {g.name} has no positive thickness: {g.thickness!r}")
    return thick


# ------------------------------------------------------------------------ geometry
def _beam_directions(mesh: ShellMesh) -> np.ndarray:
    beams = int_array(mesh.beams, 2)
    nodes = np.asarray(mesh.nodes, dtype=np.float64)
    d = nodes[beams[:, 1]] - nodes[beams[:, 0]] if len(beams) else np.zeros((0, 3))
    length = np.linalg.norm(d, axis=1)
    for i in np.flatnonzero((length == 0.0) | (beams[:, 0] == beams[:, 1])).tolist():
        raise ValueError(f"beam {i} has zero length")
    return d / np.where(length > 0, length, 1.0)[:, None]


def beam_orientations(mesh: ShellMesh) -> np.ndarray:
    """(B, 3) unit vectors, each exactly perpendicular to its beam: the way its web
    stands (`ShellMesh.beam_web`, along its plate's normal), or for a mesh without
    them the global axis least aligned with the beam (ties go to z, then y, then x)
    made perpendicular. This is the Nastran CBAR/CBEAM orientation vector v (element
    y axis) and the Abaqus first section axis n1."""
    d = _beam_directions(mesh)
    if mesh.beam_web is not None and len(mesh.beam_web) == len(d):
        web = np.asarray(mesh.beam_web, dtype=np.float64)
        web = web - np.einsum("ij,ij->i", web, d)[:, None] * d
        return web / np.linalg.norm(web, axis=1)[:, None]
    return np.array([axis_rule_web(v) for v in d]).reshape(-1, 3)


def beam_flanges(mesh: ShellMesh, web: np.ndarray) -> np.ndarray:
    """(B, 3) where each beam's flange points (`ShellMesh.beam_flange`; else beam x web)."""
    across = np.cross(_beam_directions(mesh), web)
    if mesh.beam_flange is not None and len(mesh.beam_flange) == len(across):
        sign = np.where(np.einsum("ij,ij->i", across, np.asarray(mesh.beam_flange, float)) < 0, -1.0, 1.0)
        across = across * sign[:, None]
    return across


def beam_plate_offsets(mesh: ShellMesh) -> np.ndarray:
    """(B,) distance from each beam's nodes to the plate face its web stands on (0: none)."""
    if mesh.beam_plate_offset is not None and len(mesh.beam_plate_offset) == len(mesh.beams):
        return np.asarray(mesh.beam_plate_offset, dtype=np.float64)
    return np.zeros(len(mesh.beams))


def group_profile(group: Group) -> Profile:
    return group.profile or DEFAULT_PROFILE


def material_of(mesh: ShellMesh, group: Group) -> Material:
    try:
        return mesh.materials[group.material]
    except KeyError:
        raise ValueError(f"group {group.name} names material {group.material!r}, which the mesh does not define") \
            from None


def used_materials(mesh: ShellMesh) -> list[Material]:
    """The materials the elements use, by name."""
    names = set()
    for gattr in ("quad_group", "tria_group", "beam_group"):
        for gi in np.unique(np.asarray(getattr(mesh, gattr), dtype=np.int64)).tolist():
            names.add(mesh.groups[gi].material)
    return [material_of(mesh, Group("plate", 0, None, name)) for name in sorted(names)]


def material_set_name(name: str) -> str:
    return "MAT_" + re.sub(r"[^A-Za-z0-9_]", "_", name).upper()


def element_materials(mesh: ShellMesh) -> list[str]:
    """(Q + T + B) material name of every element, in element-id order."""
    names = [g.material for g in mesh.groups]
    out = []
    for gattr in ("quad_group", "tria_group", "beam_group"):
        out += [names[gi] for gi in np.asarray(getattr(mesh, gattr), dtype=np.int64).tolist()]
    return out


def plate_side_sets(mesh: ShellMesh) -> list[tuple[str, list[int]]]:
    """Node sets (0-based nodes) of each plate's sides and whole boundary, by plate id:
    PLATE_17_SIDE_1 .. PLATE_17_SIDE_4 (side k from corner k to corner k + 1, in the
    input's corner order), PLATE_17_BOUNDARY (all its sides)."""
    by_plate: dict[int, list[tuple[int, np.ndarray]]] = {}
    for (pid, k), nodes in sorted(mesh.plate_sides.items()):
        by_plate.setdefault(int(pid), []).append((int(k), np.asarray(nodes, dtype=np.int64)))
    out = []
    for pid, sides in sorted(by_plate.items()):
        base = set_name("plate", pid)
        for k, nodes in sides:
            out.append((f"{base}_SIDE_{k}", sorted(set(nodes.tolist()))))
        out.append((f"{base}_BOUNDARY", sorted(set(np.concatenate([n for _, n in sides]).tolist()))))
    return out


def bar_properties(height: float, width: float) -> dict[str, float]:
    """Solid rectangle `height` (along the section's y / n1 axis) x `width`:
    area, I1 = width*height^3/12 (about the section's z axis), I2 =
    height*width^3/12, torsion constant J = a*b^3/3 * (1 - 0.63 b/a + 0.052 (b/a)^5)
    with a = max, b = min side (Roark)."""
    h, w = float(height), float(width)
    if not (h > 0 and w > 0):
        raise ValueError(f"beam section must have positive sizes, got {h} x {w}")
    a, b = max(h, w), min(h, w)
    r = b / a
    return {
        "A": h * w,
        "I1": w * h**3 / 12.0,
        "I2": h * w**3 / 12.0,
        "J": a * b**3 / 3.0 * (1.0 - 0.63 * r + 0.052 * r**5),
    }


ROWS_PER_WRITE = 65_536
"""Rows of a large table (nodes, elements) formatted and written at a time: the text of
a whole table, and the Python rows it is made from, cost about 300 MB on the 30 x 30
grid's 640,000 nodes and 630,000 shells, held while the caller scores the mesh."""


def write_rows(write, rows: np.ndarray, line, first: int = 0) -> None:
    """`write` the text of `rows` (a 2D array), `ROWS_PER_WRITE` at a time:
    `line(number, row)` for each, numbered from `first`; the same text as one join."""
    for lo in range(0, len(rows), ROWS_PER_WRITE):
        block = rows[lo : lo + ROWS_PER_WRITE].tolist()
        write("".join(line(first + lo + k, row) for k, row in enumerate(block)))


def write_table(write, columns: list, row_format: str) -> None:
    """`write` one line per row of `columns` (equally long sequences: int arrays, or lists
    of texts from `reals`), each `row_format` (printf style, one field per column) filled
    with that row's values, `ROWS_PER_WRITE` rows at a time. One %-format of a block
    instead of a Python call per row: the decks' tables of 640,000 nodes and 630,000
    shells took most of their writing time in per-row f-strings."""
    n = len(columns[0]) if columns else 0
    width = len(columns)
    for lo in range(0, n, ROWS_PER_WRITE):
        hi = min(n, lo + ROWS_PER_WRITE)
        values: list = [None] * ((hi - lo) * width)
        for k, column in enumerate(columns):
            part = column[lo:hi]
            values[k::width] = part.tolist() if isinstance(part, np.ndarray) else part
        write((row_format * (hi - lo)) % tuple(values))


def reals(values, width: int | None = None, reprs: np.ndarray | None = None) -> list[str]:
    """`[real(x, width) for x in values]`, fast: a finite number from 1e-4 to 1e16 in
    size (or +0.0) prints as Python's repr without an exponent, which is `real`'s text
    when it fits `width`. One that does not fit but is at least 1e-3 in size is, where
    `_real`'s first precision gives a fixed-point text with a decimal point that fits,
    that text (an exponent form of as many digits is longer, or as long and second in
    `_real`'s choice). Only the others go through `real`. `reprs`: the numbers' reprs,
    worked out already (`shared_reprs`), in their shape."""
    flat = np.asarray(values, dtype=np.float64).ravel()
    numbers = flat.tolist()
    size = np.abs(flat)
    plain = ((size >= 1e-4) & (size < 1e16)) | ((flat == 0.0) & ~np.signbit(flat))
    texts = list(map(repr, numbers)) if reprs is None else reprs.ravel().tolist()
    if width is not None:
        plain &= np.fromiter(map(len, texts), dtype=np.int64, count=len(texts)) <= width
    others = np.flatnonzero(~plain)
    if width is not None and len(others):
        others = _fixed_where_they_fit(texts, flat, others, width)
    for i in others.tolist():
        texts[i] = real(numbers[i], width)
    return texts


def _fixed_where_they_fit(texts: list[str], flat: np.ndarray, others: np.ndarray, width: int) -> np.ndarray:
    """`reals`' fixed-point texts put into `texts` at the positions `others` where they
    fit `width`; returns the positions left. The numbers of one sign share `_real`'s first
    precision, so each sign's are formatted by one %-format of them all (the same C
    formatting as one at a time; the 30 x 30 grid's Nastran deck has 300,000)."""
    x = flat[others]
    size = np.abs(x)
    fixable = (size >= 1e-3) & (size < 1e16)
    done = np.zeros(len(others), dtype=bool)
    for negative in (False, True):
        picked = np.flatnonzero(fixable & ((x < 0) == negative))
        if not len(picked):
            continue
        precision = max(1, min(17, width - 1 - negative))
        fixed = ((f"%.{precision}g\0" * len(picked)) % tuple(x[picked].tolist())).split("\0")
        for k, at, text in zip(picked.tolist(), others[picked].tolist(), fixed):
            if len(text) <= width and "." in text and "e" not in text:
                texts[at] = text
                done[k] = True
    return others[~done]


def write_real_rows(write, rows: np.ndarray, row_format: str, width: int | None = None,
                    numbers: np.ndarray | None = None, reprs: np.ndarray | None = None) -> None:
    """`write_table` of the real numbers of `rows` (a 2D array) as `reals` prints them,
    each row after its entry of `numbers` (ints) when given; `reprs`: the rows' reprs,
    worked out already (`shared_reprs`)."""
    k = rows.shape[1] if rows.ndim == 2 else 0
    for lo in range(0, len(rows), ROWS_PER_WRITE):
        block = rows[lo : lo + ROWS_PER_WRITE]
        texts = reals(block, width, None if reprs is None else reprs[lo : lo + ROWS_PER_WRITE])
        columns = [texts[j::k] for j in range(k)]
        if numbers is not None:
            columns.insert(0, numbers[lo : lo + len(block)])
        write_table(write, columns, row_format)


class _Reprs:
    def __init__(self, values: np.ndarray):
        self.values = values
        self._texts: np.ndarray | None = None

    def holds(self, values) -> bool:
        """Whether `values` are these numbers: this array, or a view of the same memory laid
        out the same way (`np.asarray(nodes, dtype=np.float64)` of an unpickled array is one)."""
        mine = self.values
        if values is mine:
            return True
        return (isinstance(values, np.ndarray) and isinstance(mine, np.ndarray) and values.dtype == mine.dtype
                and values.shape == mine.shape and values.strides == mine.strides
                and values.__array_interface__["data"][0] == mine.__array_interface__["data"][0])

    def texts(self) -> np.ndarray:
        if self._texts is None:
            flat = np.asarray(self.values, dtype=np.float64).ravel().tolist()
            self._texts = np.array(list(map(repr, flat)), dtype=object).reshape(self.values.shape)
        return self._texts


_shared: ContextVar[_Reprs | None] = ContextVar("shared_reprs", default=None)


@contextmanager
def numbers_shared(values: np.ndarray) -> Iterator[None]:
    """Within (in this thread): the reprs of `values` (an array of float64: a mesh's node
    coordinates, which the msh, bdf and inp writers all print) worked out once, for the
    first writer that asks (`shared_reprs`), and let go on leaving. Two thirds of the
    reprs the three files print on the 30 x 30 grid (1.9 million coordinates, 0.7 s each)."""
    token = _shared.set(_Reprs(values))
    try:
        yield
    finally:
        _shared.reset(token)


def shared_reprs(values: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray | None:
    """The reprs of `values[rows]` (all of `values` without `rows`) as an object array of
    its shape, where `values` are the numbers `numbers_shared` holds now (`_Reprs.holds`);
    else None (the writer works them out itself)."""
    shared = _shared.get()
    if shared is None or not shared.holds(values):
        return None
    texts = shared.texts()
    return texts if rows is None else texts[rows]
