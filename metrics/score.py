"""Score any meshio mesh / mesh file: quality + conformity + per-group breakdown."""

from __future__ import annotations

import contextlib
import io
import math
import os

import meshio
import numpy as np

from . import msh_reader
from .breakdown import per_group
from .conformity import check_conformity
from .jsonable import to_jsonable
from .measures import PAPER, WORST
from .quality import element_metrics, summarize
from .vtu_guard import MAX_INFLATED_BYTES, VtuBombError, check_vtu_inflation
from .web_groups import BlockGroups, WebSelection, web_numbers
from .webs import web_cross_sections

__all__ = ["MeshReadError", "WebSelection", "score_mesh", "score_file", "format_summary", "to_jsonable"]

# meshio cell type -> (kind, number of corner nodes kept)
_SHELL_QUAD = {"quad": 4, "quad8": 4, "quad9": 4}
_SHELL_TRIA = {"triangle": 3, "triangle6": 3, "triangle7": 3}
_BEAM = {"line": 2, "line3": 2}
_IGNORED_SILENTLY = {"vertex"}

DEFAULT_GROUP_KEYS = ("gmsh:physical", "gmsh:geometrical")

# How shipcad's exporters mark imprint-line edges, which are geometric markers
# along a line (edges of shell elements), not beams: in msh a 1-D physical group
# named "line:<id>", in vtu cell data ``kind`` 2 beside ``source_id``. Nastran
# writes them as PLOTEL and Abaqus as node sets, which meshio does not read as
# cells, so leaving them out of the beams gives the same count on every format.
MARKER_GROUP_PREFIX = "line:"
MARKER_KIND = 2

SIGNIFICANT_DIGITS = 10
"""Figures of a score are rounded to this: a Nastran deck's 16-character coordinates
carry about 15 digits, and the same mesh must score the same in every format."""


def _rounded(summary: dict) -> dict:
    return {k: float(f"{v:.{SIGNIFICANT_DIGITS}g}") if isinstance(v, float) else v for k, v in summary.items()}


class MeshReadError(ValueError):
    """A mesh file cannot be read, or holds no shell elements."""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _block_labels(mesh: meshio.Mesh, key: str, i: int, n: int):
    data = mesh.cell_data[key][i]
    arr = np.asarray(data)
    if arr.size == 0 and n == 0:
        return np.zeros(0, dtype=np.int64)
    arr = arr.reshape(n, -1)[:, 0]
    return arr


def _marker_lines(mesh: meshio.Mesh) -> list:
    """Per cell block: a boolean mask of its line cells that are imprint-line
    markers, or None (no markers known in this block)."""
    masks: list = [None] * len(mesh.cells)
    physical = mesh.cell_data.get("gmsh:physical")
    marker_tags = [
        int(tag_dim[0]) for name, tag_dim in (mesh.field_data or {}).items()
        if str(name).startswith(MARKER_GROUP_PREFIX) and len(tag_dim) >= 2 and int(tag_dim[1]) == 1
    ]
    kind = mesh.cell_data.get("kind") if "source_id" in mesh.cell_data else None
    for i, block in enumerate(mesh.cells):
        if block.type not in _BEAM:
            continue
        if physical is not None and marker_tags:
            masks[i] = np.isin(np.asarray(physical[i]).reshape(len(block.data), -1)[:, 0], marker_tags)
        elif kind is not None:
            masks[i] = np.asarray(kind[i]).reshape(len(block.data), -1)[:, 0] == MARKER_KIND
    return masks


def score_mesh(mesh: meshio.Mesh, group_key: str | None = None, webs: WebSelection | None = None) -> dict:
    """Score a meshio mesh.

    Shell cells: ``quad``/``quad8``/``quad9`` (corner nodes kept) and
    ``triangle``/``triangle6``/``triangle7``; ``line``/``line3`` cells are
    beams, except imprint-line markers as shipcad writes them (msh physical group
    ``line:<id>``, vtu ``kind`` 2; counted in ``n_marker_edges``); ``vertex`` and
    any other cell types are ignored (counted in ``ignored_cells``).
    Higher-order mid nodes are not reported as unused.

    The per-group breakdown uses cell data ``group_key`` when given, else
    ``gmsh:physical``, else ``gmsh:geometrical``, when present.

    Returns a dict:

    * ``quality``: :func:`metrics.quality.quality_summary`
    * ``web_cross_sections``: :func:`metrics.webs.web_cross_sections` on the webs
      `webs` names (:mod:`metrics.web_groups`), with ``source``: where the web
      information came from
    * ``conformity``: :func:`metrics.conformity.check_conformity`
    * ``groups``: ``{label: quality summary}`` or None; ``group_key`` used
    * ``n_nodes``, ``n_beams``, ``n_marker_edges``, ``cell_counts`` ({meshio
      type: count}),
      ``reduced_cells`` (higher-order types reduced to corners),
      ``ignored_cells``, ``warnings`` (list of str)
    """
    points = np.asarray(mesh.points, dtype=float)
    _check_finite(points)
    # degenerate elements (zero-length edges, overflowing coordinates) give NaN or
    # inf metrics, which the summary handles; numpy need not print warnings about them
    with np.errstate(all="ignore"):
        return _score_points(mesh, points, group_key, webs)


def _check_finite(points: np.ndarray) -> None:
    bad = ~np.isfinite(points)
    if bad.any():
        i, axis = (int(k) for k in np.argwhere(bad)[0])
        n_bad = int(bad.any(axis=1).sum())
        raise ValueError(
            f"node #{i + 1} (in file order) has a non-finite coordinate {'xyz'[axis] if axis < 3 else axis} = "
            f"{float(points[i, axis])!r} ({n_bad} of {len(points)} nodes are not finite)"
        )


def _score_points(mesh: meshio.Mesh, points: np.ndarray, group_key: str | None,
                  webs: WebSelection | None) -> dict:
    warnings: list[str] = []

    if group_key is not None:
        key = group_key if group_key in mesh.cell_data else None
        if key is None:
            warnings.append(
                f"cell data {group_key!r} not found (available: {sorted(mesh.cell_data)})"
            )
    else:
        key = next((k for k in DEFAULT_GROUP_KEYS if k in mesh.cell_data), None)

    quads, trias, beams = [], [], []
    qgrp, tgrp = [], []
    qnum, tnum = [], []  # group numbers, for the webs
    block_groups = BlockGroups(mesh, group_key)
    other_used = []
    cell_counts: dict[str, int] = {}
    reduced: dict[str, int] = {}
    ignored: dict[str, int] = {}
    n_markers = 0
    markers = _marker_lines(mesh)
    for i, block in enumerate(mesh.cells):
        ctype = block.type
        data = np.asarray(block.data, dtype=np.int64)
        n = len(data)
        cell_counts[ctype] = cell_counts.get(ctype, 0) + n
        if ctype in _SHELL_QUAD or ctype in _SHELL_TRIA:
            k = _SHELL_QUAD.get(ctype) or _SHELL_TRIA[ctype]
            corners = data.reshape(n, -1)[:, :k]
            if data.reshape(n, -1).shape[1] > k:
                reduced[ctype] = reduced.get(ctype, 0) + n
                other_used.append(data.reshape(n, -1)[:, k:].ravel())
            (quads if k == 4 else trias).append(corners)
            numbers = block_groups.of(i, n)
            (qnum if k == 4 else tnum).append(numbers if numbers is not None else np.full(n, -1, np.int64))
            if key is not None:
                (qgrp if k == 4 else tgrp).append(_block_labels(mesh, key, i, n))
        elif ctype in _BEAM:
            rows = data.reshape(n, -1)
            if markers[i] is not None and markers[i].any():
                n_markers += int(np.count_nonzero(markers[i]))
                other_used.append(rows[markers[i]].ravel())
                rows = rows[~markers[i]]
            beams.append(rows[:, :2])
            if rows.shape[1] > 2:
                reduced[ctype] = reduced.get(ctype, 0) + len(rows)
                other_used.append(rows[:, 2:].ravel())
        else:
            if ctype not in _IGNORED_SILENTLY:
                ignored[ctype] = ignored.get(ctype, 0) + n
            other_used.append(data.ravel())

    def cat(parts, k):
        return np.concatenate(parts) if parts else np.zeros((0, k), dtype=np.int64)

    q = cat(quads, 4)
    t = cat(trias, 3)
    b = cat(beams, 2)
    ou = np.concatenate(other_used) if other_used else None

    em = element_metrics(points, q, t)
    quality = _rounded(summarize(em))
    conformity = check_conformity(points, q, t, beams=b if len(b) else None, other_used=ou)

    lookup, web_names, source, web_warnings = web_numbers(block_groups.table, webs)
    warnings += web_warnings
    cross_sections = web_cross_sections(points, q, t, lookup[_joined(qnum)], lookup[_joined(tnum)],
                                        names=web_names, rule=(webs or WebSelection()).rule)
    cross_sections["source"] = source

    groups = None
    if key is not None:
        qg = np.concatenate(qgrp) if qgrp else np.zeros(0)
        tg = np.concatenate(tgrp) if tgrp else np.zeros(0)
        groups = {label: _rounded(summary) for label, summary in per_group(points, q, t, qg, tg, em=em).items()}

    return {
        "n_nodes": int(len(points)),
        "n_beams": int(len(b)),
        "n_marker_edges": n_markers,
        "cell_counts": cell_counts,
        "reduced_cells": reduced,
        "ignored_cells": ignored,
        "quality": quality,
        "conformity": conformity,
        "web_cross_sections": cross_sections,
        "group_key": key,
        "groups": groups,
        "warnings": warnings,
    }


def _joined(parts: list) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def _read_quietly(path_s: str) -> meshio.Mesh:
    """meshio.read, turning every failure into MeshReadError.  meshio prints
    reader errors and may even call sys.exit(1) when no reader succeeds, so
    its output is captured and SystemExit is caught too."""
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            return meshio.read(path_s)
    except (Exception, SystemExit) as exc:  # ReadError, KeyError, ..., SystemExit
        if isinstance(exc, SystemExit):
            lines = [ln.strip() for ln in out.getvalue().splitlines() if ln.strip()]
            detail = "; ".join(lines) if lines else "no meshio reader succeeded"
        else:
            detail = f"{type(exc).__name__}: {exc}"
        raise MeshReadError(_one_line(f"cannot read mesh file {path_s}: {detail}")) from None


def score_file(path, group_key: str | None = None, max_inflated_bytes: int = MAX_INFLATED_BYTES,
               webs: WebSelection | None = None) -> dict:
    """Read ``path`` with meshio and :func:`score_mesh` it (adds ``file``).

    A compressed VTU whose data would inflate to more than ``max_inflated_bytes``
    (see :mod:`metrics.vtu_guard`) is refused before meshio inflates anything.

    Raises :class:`MeshReadError` (a ValueError) with a one-line message
    naming the file when meshio cannot read it or it has no shell elements.
    """
    path_s = os.fspath(path)
    if path_s.lower().endswith(".vtu"):
        try:
            check_vtu_inflation(path_s, max_inflated_bytes)
        except VtuBombError as exc:
            raise MeshReadError(_one_line(f"refusing to read mesh file {path_s}: {exc}")) from None
        except OSError as exc:
            raise MeshReadError(_one_line(f"cannot read mesh file {path_s}: {exc}")) from None
    mesh = (msh_reader.read(path_s) if path_s.lower().endswith(".msh") else None) or _read_quietly(path_s)
    n_shell = sum(
        len(c.data) for c in mesh.cells if c.type in _SHELL_QUAD or c.type in _SHELL_TRIA
    )
    if n_shell == 0:
        types = sorted({c.type for c in mesh.cells}) or ["none"]
        raise MeshReadError(
            _one_line(f"no shell elements (quad/triangle) in mesh file {path_s}; "
                      f"cell types: {', '.join(types)}")
        )
    try:
        result = score_mesh(mesh, group_key=group_key, webs=webs)
    except (ValueError, IndexError) as exc:
        raise MeshReadError(
            _one_line(f"invalid mesh in file {path_s}: {exc}")
        ) from exc
    result["file"] = path_s
    return result


# --------------------------------------------------------------------------
# presentation / serialisation
# --------------------------------------------------------------------------
def _fmt(v, digits: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf"
        return f"{v:.{digits}f}"
    return str(v)


def format_summary(score: dict) -> str:
    """Short human-readable table of a :func:`score_mesh` result (a bare
    :func:`quality_summary` dict is accepted too)."""
    q = score.get("quality", score)
    c = score.get("conformity", {})
    rows = []
    if "file" in score:
        rows.append(("file", score["file"]))
    for m in PAPER:  # the paper's measures, as declared once in metrics.measures
        label = f"{m.label:<8} ({m.short}{', ' + m.unit if m.unit else ''})"
        if m.key == "n_elements":
            rows.append((label, f"{q.get('n_elements', 0)} ({q.get('n_quads', 0)} + {q.get('n_trias', 0)})"))
        else:
            rows.append((label, _fmt(q.get(m.key), m.digits)))
    if "n_beams" in score:
        rows.append(("beams", str(score["n_beams"])))
    if c:
        rows += [
            ("hanging nodes", _fmt(c.get("hanging_nodes"))),
            ("duplicate nodes (pairs)", _fmt(c.get("duplicate_nodes"))),
            ("free / non-manifold edges",
             f"{_fmt(c.get('free_edges'))} / {_fmt(c.get('non_manifold_edges'))}"),
        ]
        if c.get("beams_off_shell_nodes") is not None:
            rows.append(("beam nodes off shell", _fmt(c.get("beams_off_shell_nodes"))))
    rows += [
        ("rule: quad angle outside 45-135", _fmt(q.get("quads_angle_out_of_45_135"))),
        ("rule: quad aspect > 3", _fmt(q.get("quads_aspect_over_3"))),
        ("rule: tria aspect > 5", _fmt(q.get("trias_aspect_over_5"))),
        ("rule: quad warp > 10 deg", _fmt(q.get("quads_warp_over_10"))),
    ]
    for m in WORST:  # the worst-element measures, in the words of metrics.measures (as the reports)
        value = _fmt(q.get(m.key), m.digits)
        if m.key == "n_rule_violations":
            value += f" ({_fmt(q.get('pct_rule_violations'))} %)"
        rows.append((f"{m.label} ({m.unit})" if m.unit else m.label, value))
    rows += _web_rows(score.get("web_cross_sections"))
    if score.get("groups"):
        rows.append(("groups", f"{len(score['groups'])} ({score.get('group_key')})"))
    width = max(len(r[0]) for r in rows)
    return "\n".join(f"{name:<{width}}  {val}" for name, val in rows)


WEBS_LISTED = 10
"""Webs off the rule listed one per line in the summary (all are in --json)."""


def _web_rows(cs: dict | None) -> list[tuple[str, str]]:
    if not cs:
        return []
    rule = cs["rule"]
    rows = [("webs from", cs.get("source", "-"))]
    if not cs["webs"]:
        return rows
    rows.append((f"webs {rule} across everywhere", f"{cs['webs_exact_everywhere']} of {cs['webs']}"))
    if cs["cross_sections"]:
        histogram = ", ".join(f"{n} x {c}" for c, n in cs["histogram"].items())
        rows.append((f"web cross-sections {rule} across",
                     f"{cs['exact']} of {cs['cross_sections']} ({100 * cs['share_exact']:.0f} %), "
                     f"most across {cs['max_across']} (counts: {histogram})"))
    off = [(web, counts) for web, counts in (cs.get("per_web") or {}).items()
           if counts and any(c != rule for c in counts)]
    for web, counts in off[:WEBS_LISTED]:
        rows.append((f"  web {web}", " ".join(str(c) for c in counts)))
    if len(off) > WEBS_LISTED:
        rows.append(("  ...", f"{len(off) - WEBS_LISTED} more webs off the rule (--json lists all)"))
    return rows
