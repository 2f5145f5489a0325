"""The repair stage: Model -> one clean BREP + manifest + report.

1. merge entities given twice (duplicates.py), then snap points (merge close points,
   land near-miss points on plates, trim corners poking through a plate back onto it)
   and find where another plate's edge crosses a plate's plane near its edge (snap.py);
2. build every plate as a face (webs as strips, split on both cores on a large model:
   build_apart.py; those crossings as outline vertices), rods/lines as edges, response
   points as vertices;
3. ONE tolerant general fuse of all of them (fuse.py; an edge tolerance OCCT sets
   short of what it took as coincident is raised rather than the fuse repeated; by
   regions on a large model, regions.py, its cells fused on both cores:
   regions_apart.py);
4. keep what belongs to the structure, order the faces for meshing, and describe
   every face, edge and vertex of the result from the fuse's history.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from OCP.TopoDS import TopoDS_Shape

from mesher.manifest import (
    Manifest,
    MeshSizes,
)
from mesher.progress import Report, Step
from mesher.resources import collector_paused, return_free_memory
from mesher.progress import report as report_progress

from ..errors import GeometryError
from ..model import DEFAULT_THICKNESS, Model
from .faces import Piece, edge, plate_pieces, vertex
from .fuse import general_fuse, is_valid, raise_edge_tolerances
from .validity import CellChecks, check_meanwhile
from .describe import describe
from .short_edges import (SHARP_DEG, FaceEdges, extreme_warnings, extremes, sharp_corner_warnings, sharp_corners,
                          short_edge_warnings, short_edges)
from .stage_costs import StageCosts
from . import build_apart
from .triangles import triangle_splits
from .prepare import Prepared, prepare, web_layouts
from .webs import flange_cuts, web_pieces


@dataclass
class Repaired:
    shape: TopoDS_Shape
    manifest: Manifest
    report: dict
    model: Model
    """The snapped model the geometry was built from."""
    face_edges: FaceEdges | None = None
    """The description's walk of the shape's faces, for the shape checks left to
    `complete_shape_checks` (dropped once they are done)."""


def repair(model: Model, *, progress=None, parallel: bool = True, shapes_per_region: int | None = None,
           defer_shape_checks: bool = False, on_shape=None, prepared: Prepared | None = None) -> Repaired:
    """`shapes_per_region`: the size of the fuse's regions (`regions.SHAPES_PER_REGION`;
    a smaller one makes a small model fuse by regions too). `defer_shape_checks`: the
    short edges, sharp corners and extreme sizes of the result (warnings and report
    sections only; 8 s of the 30 x 30 grid's repair) are left to `complete_shape_checks`,
    which `shipcad run`'s repair child calls once the mesher has its manifest.
    `on_shape(shape)`: called with the repaired shape as soon as the description has made
    it (`describe.describe`), before its manifest; again if the shape is made anew (a fuse
    repeated because its result was not valid). `prepared`: `prepare.prepare(model)`,
    done already (by `shipcad run`'s own process while this one loaded the kernel)."""
    if prepared is None:
        prepared = prepare(model, progress)
    snapped, duplicates, fixes, edge_vertices = (prepared.snapped, list(prepared.duplicates), list(prepared.fixes),
                                                 prepared.edge_vertices)
    with StageCosts() as costs:
        t0 = time.perf_counter()

        with costs.stage("build"):
            try:
                pieces, layouts, warnings, notes = build_pieces(snapped, edge_vertices, progress,
                                                                aligned=prepared.layouts)
            except GeometryError as exc:
                raise GeometryError(f"{model.name}: repair stage, building the plates: {exc}") from None
        report_progress(progress, f"built {len(pieces)} shapes; fusing with fuzzy value {snapped.tolerance:g} mm")

        def fuse(**more):
            with costs.stage("fuse"):
                try:
                    return fuse_until_valid(pieces, snapped.tolerance, parallel, warnings, shapes_per_region, **more)
                except GeometryError as exc:
                    raise GeometryError(f"{model.name}: repair stage, general fuse: {exc}") from None

        def described(fused):
            # the fuse's threads freed their working memory into their own malloc arenas, which
            # the description (on this thread) cannot reuse: give it back to the system
            return_free_memory()
            report_progress(progress, f"fused in {costs.costs['repair.fuse']['seconds']:.2f} s")
            report_progress(progress, Step("describe"))  # the manifest of the fuse's result: not counted
            with costs.stage("describe"), collector_paused():
                return describe(snapped, pieces, fused, layouts, mesh_sizes(snapped, layouts), input_model=model,
                                on_shape=on_shape,
                                history_done=lambda: freed_early.append(let_go_once_valid(fused, pieces)))

        freed_early: list[bool] = []  # per description, whether the histories were freed in it
        report_progress(progress, Step("fuse", detail=f"{len(pieces)} shapes"))  # one OCCT call: not counted
        fused, fuzzy, fuse_info = fuse(checked_meanwhile=True)  # its check beside the description
        try:
            try:
                description = described(fused)
            except Exception:  # an invalid result may not be describable: then it is fused again below
                if fused.verdict():
                    raise
            with costs.stage("fuse"):  # what is left of the check
                fused.valid = fused.verdict()
        finally:
            fused.verdict.abandon()
        if not fused.valid:  # as if checked at once: from that fuse on, the fuse's way, then described again
            fused, fuzzy, fuse_info = fuse(first=fused)
            description = described(fused)
        shape, manifest, extra = description
        costs.costs["repair.describe"]["history_freed"] = bool(freed_early and freed_early[-1])
        warnings += fused.warnings
        # the result keeps a subset of the fuse's (checked) faces and edges: valid if it was
        valid = fused.valid
        del fused, pieces  # the fuse's histories and the arguments: not needed past the description
        warnings += extra["warnings"]
        checks = None
        if not defer_shape_checks:
            report_progress(progress, Step("short edges and sharp corners"))
            with costs.stage("sharp_corners"):
                checks = shape_checks(shape, manifest, snapped.tolerance, extra["face_edges"])
        fixes_out = [duplicate_fix(d) for d in duplicates] + [f.to_dict() for f in fixes] + extra["fixes"]
        return_free_memory()  # the histories and arguments freed above: before the files are written
        if not valid:
            raise GeometryError(f"{model.name}: the repaired shape is not valid (BRepCheck_Analyzer)")
        total = time.perf_counter() - t0
    steps = {**prepared.costs, **costs.costs}
    timings = {name.removeprefix("repair."): cost["seconds"] for name, cost in steps.items()}
    timings["check"] = 0.0
    timings["total"] = total + sum(cost["seconds"] for cost in prepared.costs.values())

    area_in = prepared.area_in
    area_out = sum(f.area for f in manifest.faces)
    report = {
        "model": model.name,
        "tolerance": model.tolerance,
        "fuzzy_value": fuzzy,
        "fuse": fuse_info,
        "valid": valid,
        "counts": {
            "input": {
                "points": len(model.points), "plates": len(model.plates), "rods": len(model.rods),
                "lines": len(model.lines), "response_points": len(model.response_points),
                "webs": sum(1 for p in model.plates.values() if p.kind == "web"),
                "openings": sum(len(p.openings) for p in model.plates.values()),
                "duplicates_merged": len(duplicates),
            },
            "output": {"faces": len(manifest.faces), "edges": len(manifest.edges),
                       "vertices": len(manifest.vertices), **extra["counts"]},
        },
        "area": area_section(area_in, area_out, duplicates),
        "fixes": fixes_out,
        "warnings": warnings,
        "notes": list(model.notes) + notes,
        "webs": {str(k): v for k, v in sorted(extra["webs"].items())},
        **_SHAPE_CHECK_SECTIONS,  # their place in the report, filled now or by complete_shape_checks
        "timings_s": {k: round(v, 4) for k, v in timings.items()},
        "resources": steps,
    }
    repaired = Repaired(shape, manifest, report, snapped, face_edges=extra["face_edges"] if checks is None else None)
    if checks is not None:
        _report_shape_checks(repaired, checks)
    return repaired


_SHAPE_CHECK_SECTIONS = {"short_edges": None, "sharp_corners": None, "extremes": None}


@dataclass
class ShapeChecks:
    short: list[dict]
    sharp: list[dict]
    sizes: dict
    warnings: list[str]


def shape_checks(shape: TopoDS_Shape, manifest: Manifest, tolerance: float,
                 walked: FaceEdges | None = None) -> ShapeChecks:
    """The result's edges shorter than the tolerance, its sharp corners and its extreme
    sizes, with their warnings. `walked`: the shape's faces walked already (the description's)."""
    with collector_paused():
        short = short_edges(manifest, tolerance)
        warnings = short_edge_warnings(short, tolerance)
        walked = walked or FaceEdges(shape)
        sharp = sharp_corners(shape, manifest, walked=walked)
        warnings += sharp_corner_warnings(sharp)
        sizes = extremes(shape, manifest, tolerance, walked)
        del walked
        warnings += extreme_warnings(sizes, tolerance)
    return ShapeChecks(short, sharp, sizes, warnings)


def _report_shape_checks(repaired: Repaired, checks: ShapeChecks) -> None:
    report, tolerance = repaired.report, repaired.model.tolerance
    report["warnings"] += checks.warnings
    report["short_edges"] = {"tolerance": tolerance, "count": len(checks.short), "edges": checks.short}
    report["sharp_corners"] = {"limit_deg": SHARP_DEG, "count": len(checks.sharp), "corners": checks.sharp}
    report["extremes"] = checks.sizes


def complete_shape_checks(repaired: Repaired) -> None:
    """What `repair(defer_shape_checks=True)` left: the shape checks, into the report
    (their warnings after the others, their step's time and costs in `timings_s` and
    `resources` in the order an undeferred repair gives them). Needs the shape and the
    manifest; a report already complete is left as it is."""
    report = repaired.report
    if report.get("short_edges") is not None:
        return
    with StageCosts() as costs:
        with costs.stage("sharp_corners"):
            checks = shape_checks(repaired.shape, repaired.manifest, repaired.model.tolerance, repaired.face_edges)
    repaired.face_edges = None
    _report_shape_checks(repaired, checks)
    cost = costs.costs["repair.sharp_corners"]
    timings = report["timings_s"]
    report["timings_s"] = {**{k: v for k, v in timings.items() if k not in ("check", "total")},
                           "sharp_corners": cost["seconds"], "check": timings["check"],
                           "total": round(timings["total"] + cost["seconds"], 4)}
    resources = report.setdefault("resources", {})
    entry = {**cost, "process": resources.get("repair", {}).get("process", cost["process"])}
    ordered = {}
    for name, value in resources.items():  # after the repair's own steps, before the files'
        if name.startswith("write.") and "repair.sharp_corners" not in ordered:
            ordered["repair.sharp_corners"] = entry
        ordered[name] = value
    ordered.setdefault("repair.sharp_corners", entry)
    report["resources"] = ordered


def duplicate_fix(duplicate) -> dict:
    return {"kind": "merged_duplicate", "entities": [duplicate.dropped, duplicate.kept], "distance": 0.0,
            "detail": duplicate.text()}


def area_section(area_in: float, area_out: float, duplicates) -> dict:
    """The input area is the deduplicated one (what a correct repair keeps): the error is
    measured against it, and the area the duplicates added is listed apart."""
    section = {"input_mm2": area_in, "output_mm2": area_out,
               "relative_error": (area_out - area_in) / area_in if area_in else 0.0}
    if duplicates:
        extra = sum(d.area for d in duplicates)
        section["input_with_duplicates_mm2"] = area_in + extra
        section["duplicates_mm2"] = extra
        section["relative_error_with_duplicates"] = (area_out - area_in - extra) / (area_in + extra) if area_in + extra else 0.0
        section["duplicates"] = [{"entity": d.dropped, "merged_into": d.kept, "area_mm2": d.area}
                                 for d in duplicates if d.area]
    return section


def let_go_once_valid(fused, pieces) -> bool:
    """Free the fuse's histories and the pieces' shapes (`describe`'s `history_done`)
    where the fuse's result is known to be valid by now (`Verdict.settled`): nothing will
    be fused or described again. On the 30 x 30 grid they held 186 MB of the repair's
    peak, under the manifest's entries made next. Where the check is still going on, or
    said no, they stay (a fuse repeated starts from them). Returns whether it freed them."""
    verdict = fused.verdict
    if verdict is None or not verdict.settled():
        return False
    fused.let_go_of_history()
    for piece in pieces:
        piece.let_go_of_shapes()
    return_free_memory()
    return True


def fuse_until_valid(pieces, tolerance: float, parallel: bool, warnings: list[str],
                     shapes_per_region: int | None = None, checked_meanwhile: bool = False, first=None):
    """The general fuse with fuzzy value = tolerance, once. The snapping before it has
    put the vertices where plates cross near an edge; where OCCT still sets an edge's
    tolerance short of the distance it took as coincident, the tolerance is raised
    (`raise_edge_tolerances`). Only a face that stays invalid makes the fuse repeat,
    with a tenth of the fuzzy value. Returns the fuse, its fuzzy value and what was
    done (`runs`, `raised_edges`).

    `checked_meanwhile`: the first fuse is returned at once, its check begun
    (`validity.check_meanwhile`: the fuse's `verdict()`, in a child on a large model) and
    `valid` not set; the caller describes it meanwhile. Should the verdict be no, the
    caller passes that fuse back as `first`, and this goes on from its check as it would
    have (the same fuses, the same result)."""
    fuzzy = tolerance
    runs = 0
    while True:
        if first is not None:
            fused, first = first, None
            fused.valid = False
        elif checked_meanwhile and runs == 0:
            cells = CellChecks()  # a fuse by regions' cells checked while it goes on
            try:
                fused = general_fuse(pieces, fuzzy, parallel=parallel, shapes_per_region=shapes_per_region,
                                     cell_checks=cells)
                fused.verdict = check_meanwhile(fused.result, parallel, cells=cells)
            except BaseException:
                cells.abandon()
                raise
            info = {"runs": 1, "raised_edges": [], **fused.info}
            if "cells_fused" in info:
                info["faces_found_valid_in_cells"] = fused.verdict.found_valid_before()
            return fused, fuzzy, info
        else:
            fused = general_fuse(pieces, fuzzy, parallel=parallel, shapes_per_region=shapes_per_region)
            fused.valid = is_valid(fused.result, parallel)
        runs += 1
        raised: list[dict] = []
        if not fused.valid:
            raised = raise_edge_tolerances(fused.result, fuzzy)
            fused.valid = raised is not None and is_valid(fused.result, parallel)
        if fused.valid or fuzzy < 1e-4:
            return fused, fuzzy, {"runs": runs, "raised_edges": raised or [], **fused.info}
        warnings.append(f"the fuse with fuzzy value {fuzzy:g} mm gave an invalid face; repeated with {fuzzy / 10:g} mm")
        fuzzy /= 10


def plate_thickness(model: Model, plate) -> float:
    return plate.thickness if plate.thickness is not None else DEFAULT_THICKNESS


def build_pieces(model: Model, edge_vertices: dict | None = None, progress: Report | None = None,
                 apart: bool = True, aligned: dict | None = None):
    """`edge_vertices`: plate id -> vertices to add to its outline (`snap.edge_crossings`);
    `progress` counts the plates built; `apart`: a large model's webs are split partly in
    a child, on the second core (`build_apart`; the same pieces). `aligned`: the webs'
    layouts (`prepare.web_layouts`), worked out already."""
    n = model.hints.elements_across_web
    if aligned is None:
        aligned = web_layouts(model)

    def build_web(ident):
        plate = model.plates[ident]
        corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
        return web_pieces(plate, corners, plate_thickness(model, plate), n, model.tolerance, aligned[ident])

    webs = [ident for ident in sorted(model.plates) if model.plates[ident].kind == "web"]
    others = [ident for ident in sorted(model.plates) if model.plates[ident].kind != "web"]
    costs = [build_apart.split_seconds(len(model.plates[i].openings), len(aligned[i].stiffeners) + len(aligned[i].cuts))
             for i in webs]

    def meanwhile():
        """The other plates and pieces, while a child splits webs; a failure is kept to be
        raised once every plate is built (a plate's, then the other pieces')."""
        built, failed = {}, {}
        for done, ident in enumerate(others):
            report_progress(progress, Step("build", done=done, total=len(model.plates), unit="plates"))
            plate = model.plates[ident]
            try:
                built[ident] = (plate_pieces(model, plate, plate_thickness(model, plate),
                                             (edge_vertices or {}).get(ident, ())), None)
            except GeometryError as exc:
                failed[ident] = str(exc)
                return built, failed, None  # the plates after it have larger ids
        try:
            return built, failed, other_pieces(model, aligned)
        except GeometryError as exc:
            return built, failed, exc

    def taken(count: int) -> None:
        report_progress(progress, Step("build", done=len(others) + count, total=len(model.plates), unit="plates"))

    webs_built, webs_failed, (built, failed, after) = build_apart.split_all(webs, costs, build_web, meanwhile, taken,
                                                                            apart=apart)
    built.update(webs_built)
    failed.update(webs_failed)
    if failed:
        first = min(failed)  # the first in id order, whichever process met it
        raise GeometryError(f"plate {first}: {failed[first]}")
    if isinstance(after, GeometryError):
        raise after
    report_progress(progress, Step("build", done=len(model.plates), total=len(model.plates), unit="plates"))
    pieces: list[Piece] = []
    layouts = {}
    warnings: list[str] = []
    for ident in sorted(model.plates):
        own, lay = built[ident]
        pieces += own
        if lay is not None:
            layouts[ident] = lay
            warnings += list(lay.problems)
    notes = []
    defaulted = sum(1 for plate in model.plates.values() if plate.thickness is None)
    if defaulted:
        notes.append(f"{defaulted} plate(s) carry no thickness and take the default {DEFAULT_THICKNESS:g} mm")
    return pieces + after, layouts, warnings, notes


def other_pieces(model: Model, aligned: dict) -> list[Piece]:
    """What goes into the fuse besides the plates: the cuts across flanges, the splits of
    triangular plates, the rods, the imprint lines and the response points."""
    pieces = flange_cuts(model, aligned) + triangle_splits(model)
    for ident in sorted(model.rods):
        a, b = model.rods[ident].points
        pieces.append(Piece(edge(model.xyz(a), model.xyz(b)), "rod", ("rod", ident)))
    for ident in sorted(model.lines):
        a, b = model.lines[ident].points
        pieces.append(Piece(edge(model.xyz(a), model.xyz(b)), "line", ("line", ident)))
    plates_near = _PlatesNear(model) if model.response_points else None
    for ident in sorted(model.response_points):
        xyz = _land_on_structure(model, np.array(model.response_points[ident].xyz), plates_near)
        pieces.append(Piece(vertex(xyz), "response_point", ("response_point", ident)))
    return pieces


class _PlatesNear:
    """The plates' corners, the boxes around them (grown by the tolerance) in a
    `BoxIndex`, and whether each is warped: built once for all response points (each
    point tested every plate, its corners and its warp again: points x plates)."""

    def __init__(self, model: Model):
        from ..geom import corners_array, is_warped
        from .box_index import BoxIndex

        self.ids = sorted(model.plates)
        self.corners = [corners_array(model, model.plates[i]) for i in self.ids]
        self.warped = [len(c) == 4 and is_warped(c) for c in self.corners]
        self.lows = np.array([c.min(axis=0) for c in self.corners]).reshape(-1, 3) - model.tolerance
        self.highs = np.array([c.max(axis=0) for c in self.corners]).reshape(-1, 3) + model.tolerance
        self.index = BoxIndex(self.lows, self.highs)


def _land_on_structure(model: Model, xyz: np.ndarray, near: _PlatesNear | None = None) -> np.ndarray:
    """Project a response point within the tolerance of a planar plate onto it (the
    nearest such plate; the first in id order of equally near ones)."""
    from ..geom import distance_point_to_polygon, local_frame

    near = near or _PlatesNear(model)
    best, best_point = math.inf, xyz
    for k in near.index.near(xyz, xyz):
        corners, lo, hi = near.corners[k], near.lows[k], near.highs[k]
        if np.any(xyz < lo) or np.any(xyz > hi) or near.warped[k]:
            continue
        d = distance_point_to_polygon(xyz, corners)
        if d < best:
            origin, _, _, normal = local_frame(corners)
            best, best_point = d, xyz - np.dot(xyz - origin, normal) * normal
    return best_point if best <= model.tolerance else xyz


def mesh_sizes(model: Model, layouts) -> MeshSizes:
    h = model.hints
    strip_heights = [lay.height * min(lay.ratios) for lay in layouts.values()]
    if h.target_size is not None:
        target = h.target_size
    else:
        from ..geom import corners_array

        spans = [np.ptp(corners_array(model, p), axis=0).max() for p in model.plates.values()]
        target = float(np.median(spans)) / 8 if spans else 100.0
        if strip_heights:
            target = min(target, max(strip_heights) * 1.5)
    min_size = h.min_size if h.min_size is not None else target / 10
    max_size = h.max_size if h.max_size is not None else target * 2
    max_size = max(max_size, target)
    min_size = min(min_size, target)
    return MeshSizes(target_size=float(target), min_size=float(min_size), max_size=float(max_size),
                     elements_across_web=h.elements_across_web)
