"""The repair's preparation: what it works out from the model alone, before any shape.

Duplicates merged, points snapped onto plates and merged, overshoots trimmed, the
vertices the plates' outlines gain where another plate's edge crosses them or a sharp
corner ends on them (`snap`), and every web's layout lined up with the webs it meets
(`webs.web_layout`, `alignment.align`): numpy alone, no geometry kernel (this module and
those it uses never import OCP). `shipcad run` prepares a model of up to 400 plates in
its own process while the repair's child, forked at the start, still loads the kernel
(a second), and sends the child the preparation with its job
(`repair_process.prepared_ahead`): the child starts on the shapes as soon as the kernel
is loaded. The same functions on the same model, so the same numbers, wherever it runs.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mesher.progress import Step
from mesher.progress import report as report_progress

from ..model import Model
from .alignment import align
from .duplicates import merge_duplicates, plate_area
from .snap import edge_crossings, overshoot_reach, sharp_corner_vertices, snap, trim_overshoots
from .stage_costs import StageCosts
from .webs import crossing_segments, oriented_corners, parameters_remembered, point_boxes, segment_boxes, web_layout


@dataclass
class Prepared:
    snapped: Model
    duplicates: list
    """Every duplicate merged (`duplicates.Duplicate`): the input's, then those snapping made."""
    fixes: list
    """The snap's fixes (`snap.Fix`), in the order the report lists them."""
    edge_vertices: dict
    """Plate id -> the vertices its outline gains (`snap.EdgeVertex`), along its edges."""
    layouts: dict
    """Web id -> its layout, lined up (`align`)."""
    area_in: float
    """The plates' area once duplicates are merged (what a correct repair keeps)."""
    costs: dict
    """The steps' costs (`StageCosts`): "repair.snap", "repair.layouts"."""
    process: str = ""
    """The process that prepared the model where it is not the repair's (its timeline's name)."""


def prepare(model: Model, progress=None) -> Prepared:
    """The kernel-free steps of the repair of `model` (the module's docstring)."""
    with StageCosts() as costs:
        with costs.stage("snap"):
            report_progress(progress, Step("snap"))
            deduplicated, duplicates = merge_duplicates(model)
            snapped, fixes = snap(deduplicated)
            # snapping can bring a plate onto another one only now: merge those too
            snapped, late_duplicates = merge_duplicates(replace(snapped, duplicates=()))
            duplicates += late_duplicates
            snapped, trims = trim_overshoots(snapped, overshoot_reach(snapped))
            edge_vertices, crossing_fixes = edge_crossings(snapped)
            at_sharp_corners, sharp_fixes = sharp_corner_vertices(snapped, overshoot_reach(snapped))
            for ident, extra in at_sharp_corners.items():
                edge_vertices[ident] = sorted(edge_vertices.get(ident, []) + extra, key=lambda v: (v.edge, v.along))
            fixes += trims + crossing_fixes + sharp_fixes
            area_in = input_area(deduplicated) - sum(d.area for d in late_duplicates)
        report_progress(progress, f"snapped: {len(fixes)} fix(es)")
        with costs.stage("layouts"):
            report_progress(progress, Step("layouts"))
            layouts = web_layouts(snapped)
    return Prepared(snapped, duplicates, fixes, edge_vertices, layouts, area_in, costs.costs)


def input_area(model: Model) -> float:
    """Plates (warped ones as bilinear patches) minus the part of every opening inside them."""
    return sum(plate_area(model, p) for p in model.plates.values())


def web_layouts(model: Model) -> dict:
    """Every web's layout (`webs.web_layout`), lined up with the webs it meets (`align`)."""
    n = model.hints.elements_across_web
    webs = {}
    all_points = np.array([model.points[i].xyz for i in sorted(model.points)], dtype=float)
    sides = crossing_segments(model)
    near_points, near_sides = point_boxes(all_points), segment_boxes(sides)
    with parameters_remembered():
        for ident in sorted(model.plates):
            plate = model.plates[ident]
            if plate.kind == "web":
                corners = np.array([model.points[c].xyz for c in plate.corners], dtype=float)
                webs[ident] = (oriented_corners(corners)[0], web_layout(plate, corners, n, model.tolerance, all_points,
                                                                        sides, near_points, near_sides))
        return align(webs, model.tolerance, n)


__all__ = ["Prepared", "input_area", "prepare", "web_layouts"]
