"""What the report shows, as plain data: one row per plate of the dictionary, the worst
elements, the repair's fixes and warnings placed in the model, the response points.
Everything here is computed from the mesh, its manifest and the two reports; nothing
depends on time or on the order of dictionaries, so the same mesh gives the same page.
"""
from __future__ import annotations

import math
import re

import numpy as np

from metrics.arrays import distinct
from metrics.elements import RULE_BITS, rules_broken

from ..manifest import Manifest
from ..mesh import ShellMesh

WORST_SHOWN = 20
ROLE_ORDER = ("web_strip", "flange", "regular", "warped")

_SECTION_KIND = {
    "point": "point", "points": "point",
    "plate": "plate", "surfaces": "plate", "websurfaces": "plate", "surfaceswithholes": "plate", "web": "plate",
    "rod": "rod", "stiffeners": "rod",
    "line": "line", "edges": "line",
    "response_point": "response_point", "pointsforresponse": "response_point", "response": "response_point",
}
"""How the repair report names an entity's kind (native or legacy section) -> the manifest's source kind."""
_ENTITY = re.compile(r"^\s*([A-Za-z_ ]+?)\s+(\d+(?:\s*,\s*\d+)*)")


def plate_rows(mesh: ShellMesh, manifest: Manifest | None, quality: dict) -> list[dict]:
    """One row per plate of the dictionary: the plates the manifest's faces came from,
    and any plate group of the mesh besides. A plate merged into another (an overlap
    made one face) is counted with the faces it shares."""
    n_quads = len(mesh.quads)
    shell_group = np.concatenate([np.asarray(mesh.quad_group, dtype=np.int64),
                                  np.asarray(mesh.tria_group, dtype=np.int64)])
    shell_face = None
    if mesh.quad_face is not None and mesh.tria_face is not None:
        shell_face = np.concatenate([np.asarray(mesh.quad_face, dtype=np.int64),
                                     np.asarray(mesh.tria_face, dtype=np.int64)])
    roles: dict[int, set[str]] = {}
    faces_of: dict[int, list[int]] = {}
    thickness: dict[int, float] = {}
    for face in (manifest.faces if manifest else []):
        for source in face.sources:
            if source.kind == "plate":
                roles.setdefault(source.id, set()).add(face.role)
                faces_of.setdefault(source.id, []).append(face.index)
                thickness.setdefault(source.id, face.thickness)
    group_of = {g.id: k for k, g in enumerate(mesh.groups) if g.kind == "plate"}
    plate_ids = sorted(set(roles) | set(group_of))
    violating = quality["violations"] != 0
    eta = quality["eta"]
    by_group = _members_by(shell_group, len(mesh.groups))
    by_face = _members_by(shell_face, int(shell_face.max(initial=0)) + 1) if shell_face is not None else None

    rows = []
    for pid in plate_ids:
        if by_face is not None and pid in faces_of:
            members = np.sort(np.concatenate([by_face(f) for f in faces_of[pid]]))
        elif pid in group_of:
            members = by_group(group_of[pid])
        else:
            members = np.zeros(0, dtype=np.int64)
        quads = members[members < n_quads]
        groups = distinct(shell_group[members]).tolist()
        worst = _worst_of(members, quality)
        g = mesh.groups[group_of[pid]] if pid in group_of else None
        thick = g.thickness if g is not None and g.thickness is not None else thickness.get(pid)
        rows.append({
            "plate": pid,
            "kind": "+".join(r for r in ROLE_ORDER if r in roles.get(pid, ())) or "-",
            "thickness": thick,
            "elements": int(len(members)), "quads": int(len(quads)), "trias": int(len(members) - len(quads)),
            "eta_bar": _round(100.0 * math.fsum(eta[quads].tolist()) / len(quads)) if len(quads) else None,
            "worst": worst,
            "violations": int(np.count_nonzero(violating[members])),
            "groups": groups,
            "shared_with": sorted({mesh.groups[k].id for k in groups if mesh.groups[k].id != pid
                                   and mesh.groups[k].kind == "plate"}),
        })
    return rows


def _members_by(labels: np.ndarray, n_labels: int):
    """label -> the sorted indices of the elements with that label (one sort for all)."""
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(n_labels + 1))

    def members(label: int) -> np.ndarray:
        if not 0 <= label < n_labels:
            return np.zeros(0, dtype=np.int64)
        return order[bounds[label]:bounds[label + 1]]

    return members


def _worst_of(members: np.ndarray, quality: dict) -> dict | None:
    """The element of `members` with the smallest angle (ties: larger aspect ratio, then number)."""
    if not len(members):
        return None
    lo, aspect = quality["min_angle_deg"][members], quality["aspect_ratio"][members]
    pick = int(members[np.lexsort((members, -aspect, lo))[0]])
    return {"index": pick, "element": pick + 1, "min_angle_deg": _round(quality["min_angle_deg"][pick]),
            "aspect_ratio": _round(quality["aspect_ratio"][pick])}


def worst_elements(mesh: ShellMesh, quality: dict, n: int = WORST_SHOWN) -> dict:
    """The `n` shell elements with the smallest angle and the `n` with the largest aspect
    ratio (the rankings of `metrics.worst_elements`), with their plate and rules broken."""
    lo, aspect = quality["min_angle_deg"], quality["aspect_ratio"]
    index = np.arange(len(lo))
    n_quads = len(mesh.quads)
    shell_group = np.concatenate([np.asarray(mesh.quad_group, dtype=np.int64),
                                  np.asarray(mesh.tria_group, dtype=np.int64)])

    def entry(i: int) -> dict:
        return {"index": i, "element": i + 1, "kind": "quad" if i < n_quads else "tria",
                "plate": mesh.groups[int(shell_group[i])].name,
                "min_angle_deg": _round(lo[i]), "max_angle_deg": _round(quality["max_angle_deg"][i]),
                "aspect_ratio": _round(aspect[i]), "eta": _round(quality["eta"][i], 4),
                "rules": rules_broken(int(quality["violations"][i]))}

    return {"by_angle": [entry(int(i)) for i in np.lexsort((index, -aspect, lo))[:n]],
            "by_aspect": [entry(int(i)) for i in np.lexsort((index, lo, -aspect))[:n]]}


def response_points(mesh: ShellMesh, manifest: Manifest | None) -> list[dict]:
    """Every response point: where the mesh has its node, else where the manifest puts it."""
    out = {pid: {"id": int(pid), "xyz": _xyz(mesh.nodes[node]), "node": int(node) + 1}
           for pid, node in mesh.point_nodes.items()}
    for v in (manifest.vertices if manifest else []):
        for s in v.sources:
            if s.kind == "response_point" and s.id not in out:
                out[s.id] = {"id": int(s.id), "xyz": _xyz(v.xyz), "node": None}
    return [out[k] for k in sorted(out)]


def mesh_problems(report: dict, points: list[dict]) -> list[dict]:
    """What the checks found wrong in the mesh, placed: the hanging nodes report.json names
    (its first examples) and the response points that are not mesh nodes."""
    conformity = ((report.get("scores") or {}).get("conformity") or {})
    items = []
    for example in _dicts(conformity.get("hanging_node_examples")):
        xyz = _point(example.get("xyz"))
        if xyz is not None:
            edge = example.get("edge") or []
            on = f" on the edge of nodes {', '.join(str(int(n) + 1) for n in edge)}" if len(edge) == 2 else ""
            items.append({"type": "hanging node", "text": f"hanging node {int(example.get('node', -1)) + 1}{on}",
                          "xyz": xyz})
    for point in points:
        if point["node"] is None:
            items.append({"type": "response point", "text": f"response point {point['id']} is not a mesh node",
                          "xyz": point["xyz"]})
    return items


def repair_items(repair: dict | None, manifest: Manifest | None) -> list[dict]:
    """The repair's fixes, warnings, short edges and sharp corners, each with the
    entities it names and, where the manifest can place them, a position. The repair
    report is read as found in the folder: entries not of the expected shape are skipped."""
    if not isinstance(repair, dict):
        return []
    locate = _locator(manifest)
    items = []
    for fix in _dicts(repair.get("fixes")):
        entities = [str(e) for e in fix.get("entities") or [] if isinstance(e, (str, int))] \
            if isinstance(fix.get("entities"), list) else []
        text = f"{fix.get('kind', 'fix')}: {', '.join(entities)}"
        if isinstance(fix.get("distance"), (int, float)) and fix["distance"]:
            text += f" ({fix['distance']:g} mm)"
        if fix.get("detail"):
            text += f"; {fix['detail']}"
        items.append({"type": "fix", "text": text, "xyz": locate(entities)})
    for warning in repair.get("warnings") or [] if isinstance(repair.get("warnings"), list) else []:
        items.append({"type": "warning", "text": str(warning), "xyz": locate([str(warning).split(":")[0]])})
    short = repair.get("short_edges")
    for edge in _dicts(short.get("edges") if isinstance(short, dict) else None):
        sources = edge.get("sources") if isinstance(edge.get("sources"), list) else []
        items.append({"type": "short edge", "text": f"edge {edge.get('edge')}: {edge.get('length_mm')} mm, "
                      f"{', '.join(map(str, sources))}", "xyz": _point(edge.get("midpoint"))})
    sharp = repair.get("sharp_corners")
    for corner in _dicts(sharp.get("corners") if isinstance(sharp, dict) else None):
        items.append({"type": "sharp corner", "text": f"vertex {corner.get('vertex')}: {corner.get('angle_deg')} deg",
                      "xyz": _point(corner.get("xyz"))})
    return items


def _dicts(entries) -> list[dict]:
    return [e for e in entries if isinstance(e, dict)] if isinstance(entries, list) else []


def _point(value) -> list[float] | None:
    """Three finite numbers as a position, else None."""
    if (isinstance(value, list) and len(value) == 3 and all(isinstance(v, (int, float)) for v in value)
            and all(math.isfinite(v) for v in value)):
        return _xyz(value)
    return None


def _locator(manifest: Manifest | None):
    """entities ("Points 117", "WebSurfaces 112, 111", "plate 4") -> the mean position of
    the manifest entities they came from (vertices, face centroids by area, edge midpoints).
    The positions are gathered at the first question: a repair without fixes or warnings
    asks none (the 30 x 30 grid's 260,000 entities took 0.4 s)."""
    places: dict[tuple[str, int], list[tuple[list[float], float]]] = {}
    gathered = False

    def gather() -> None:
        for v in (manifest.vertices if manifest else []):
            for s in v.sources:
                places.setdefault((s.kind, s.id), []).append((list(v.xyz), 1.0))
        for f in (manifest.faces if manifest else []):
            for s in f.sources:
                places.setdefault((s.kind, s.id), []).append((list(f.centroid), max(f.area, 1e-9)))
        for e in (manifest.edges if manifest else []):
            for s in e.sources:
                if s.kind in ("rod", "line"):
                    places.setdefault((s.kind, s.id), []).append((list(e.midpoint), max(e.length, 1e-9)))

    def locate(entities: list[str]):
        nonlocal gathered
        if not gathered:
            gather()
            gathered = True
        found = []
        for entity in entities:
            m = _ENTITY.match(entity)
            if not m:
                continue
            kind = _SECTION_KIND.get(m.group(1).strip().lower().replace(" ", ""))
            for ident in m.group(2).split(","):
                found += places.get((kind, int(ident)), [])
        if not found:
            return None
        weights = np.array([w for _, w in found])
        return _xyz((np.array([p for p, _ in found]) * weights[:, None]).sum(axis=0) / weights.sum())

    return locate


def rule_descriptions() -> list[dict]:
    return [{"bit": value, "key": key, "text": text} for value, key, text in RULE_BITS]


def _xyz(p) -> list[float]:
    return [round(float(c), 3) for c in p]


def _round(value, digits: int = 3):
    value = float(value)
    return round(value, digits) if math.isfinite(value) else None
