"""report.html: one self-contained page (its script and style inlined from this package,
no network) with the mesh in an interactive 3D view and every figure of report.json
that an analyst judges a mesh by.

    write_report(mesh, report, folder / "report.html", manifest=manifest, repair=repair_report)

The static parts (summary, tables, plots) are HTML written here; viewer.js draws the
mesh from compact arrays (`arrays.packed_mesh`) and links the tables to the view.
"""
from __future__ import annotations

import json
import math
from html import escape
from importlib import resources
from pathlib import Path

import numpy as np

from metrics.measures import PAPER

from ..manifest import Manifest
from ..mesh import ShellMesh
from . import content, plots
from .arrays import outline_edges, packed_mesh
from .reference import MAX_ELEMENTS_FACTOR, TARGETS, reference_figures

REPORT_HTML = "report.html"
EDGE_LIMIT = 200_000
"""Above this many shell elements the view draws only the plates' outlines, not every
element's edges, until asked (the lighter representation of a large model)."""


def _asset(name: str) -> str:
    return resources.files(__package__).joinpath(name).read_text(encoding="utf-8")


def shell_quality(mesh: ShellMesh, manifest: Manifest | None, em: dict | None = None) -> dict:
    """`metrics.elements.element_quality` of the shells, the triangles on web strips marked;
    `em`: `metrics.quality.element_metrics` of the shells, when computed already (scoring)."""
    from metrics.elements import element_quality

    on_web = None
    if manifest is not None and mesh.tria_face is not None:
        webs = [f.index for f in manifest.faces if f.role == "web_strip"]
        on_web = np.isin(np.asarray(mesh.tria_face, dtype=np.int64), webs)
    return element_quality(mesh.nodes, mesh.quads, mesh.trias, tria_on_web=on_web, em=em)


def report_html(mesh: ShellMesh, report: dict, manifest: Manifest | None = None, repair: dict | None = None,
                quality: dict | None = None) -> str:
    """The page as a string (deterministic: the same inputs give the same text);
    `quality`: `shell_quality(mesh, manifest)`, when the caller has it already."""
    from ..export.vtu import material_codes

    quality = quality if quality is not None else shell_quality(mesh, manifest)
    shell_group = np.concatenate([np.asarray(mesh.quad_group, dtype=np.int64),
                                  np.asarray(mesh.tria_group, dtype=np.int64)])
    rows = content.plate_rows(mesh, manifest, quality)
    worst = content.worst_elements(mesh, quality)
    repair_items = content.repair_items(repair, manifest)
    points = content.response_points(mesh, manifest)
    problems = content.mesh_problems(report, points)
    materials, material_names = material_codes(mesh.groups)
    role_of_plate = {r["plate"]: r["kind"] for r in rows}
    groups = [{"name": g.name, "kind": g.kind, "id": g.id, "thickness": g.thickness,
               "material": int(materials[k]), "role": role_of_plate.get(g.id, g.kind) if g.kind == "plate" else g.kind}
              for k, g in enumerate(mesh.groups)]
    n_shells = len(shell_group)
    data = {
        "model": report.get("model"),
        "groups": groups,
        "materials": ["no material"] + material_names,  # code 0: a group that names none
        "plates": rows,
        "worst": worst,
        "repair": repair_items,
        "problems": problems,
        "points": points,
        "rules": content.rule_descriptions(),
        "edges_by_default": n_shells <= EDGE_LIMIT,
        "mesh": packed_mesh(mesh.nodes, mesh.quads, mesh.trias, shell_group, mesh.beams,
                            np.asarray(mesh.beam_group, dtype=np.int64), quality,
                            outline_edges(mesh.quads, mesh.trias, shell_group)),
    }
    title = f"shipcad report: {report.get('model')}"
    sections = [
        _header(report, len(mesh.nodes)),
        _viewer(),
        _summary(report, problems),
        _plates_table(rows),
        _plots(quality, len(mesh.quads), rows),
        _worst_tables(worst),
        _repair_table(repair_items, repair),
    ]
    # no "<", ">" or "&" inside the script element: text from the folder cannot end it or open another
    payload = (json.dumps(data, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
               .replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026"))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; script-src 'unsafe-inline'; "
            "style-src 'unsafe-inline'; img-src data:; connect-src data:\">"
            f"<title>{escape(title)}</title><style>{_asset('report.css')}</style></head><body>\n"
            + "\n".join(sections)
            + f"\n<script type=\"application/json\" id=\"shipcad-data\">{payload}</script>\n"
            + f"<script>{_asset('viewer.js')}</script>\n</body></html>\n")


def write_report(mesh: ShellMesh, report: dict, path, manifest: Manifest | None = None,
                 repair: dict | None = None, quality: dict | None = None) -> Path:
    """Write report.html to `path` atomically (nothing under the name on an error)."""
    from ..export._common import atomic_path

    text = report_html(mesh, report, manifest, repair, quality)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8", newline="\n")
    return Path(path)


# ----------------------------------------------------------------------------- sections
def _fmt(value, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}"
    return f"{value:,.{digits}f}"


def _table(head: list[str], rows: list[list[str]], cls: str = "", attrs: list[str] | None = None) -> str:
    """A table of already escaped cells; `attrs` per row (already escaped)."""
    out = [f'<table class="{cls}"><thead><tr>' + "".join(f"<th>{h}</th>" for h in head) + "</tr></thead><tbody>"]
    for k, row in enumerate(rows):
        extra = f" {attrs[k]}" if attrs else ""
        out.append(f"<tr{extra}>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _header(report: dict, n_nodes: int) -> str:
    counts = report.get("counts") or {}
    flag = report.get("quality_flag") or {}
    state = "raised" if flag.get("raised") else "not raised"
    reasons = ", ".join(flag.get("reasons") or []) or "-"
    return (f'<header><h1>{escape(str(report.get("model")))}</h1><p>backend {escape(str(report.get("backend")))}; '
            f'{_fmt(counts.get("nodes", n_nodes))} nodes, {_fmt(counts.get("quads"))} quads, '
            f'{_fmt(counts.get("trias"))} triangles, {_fmt(counts.get("beams"))} beams. '
            f'<span class="flag flag-{"on" if flag.get("raised") else "off"}" id="quality-flag">quality flag '
            f'{state}</span> (reasons: {escape(reasons)}; tau_min {_fmt(flag.get("tau_min"))})</p></header>')


def _viewer() -> str:
    modes = [("source", "source plate"), ("kind", "kind"), ("thickness", "thickness"), ("material", "material"),
             ("eta", "eta"), ("aspect", "aspect ratio"), ("deviation", "angle deviation"),
             ("violations", "class-rule violations")]
    options = "".join(f'<option value="{k}">{escape(v)}</option>' for k, v in modes)
    return ('<section id="view-section"><h2>3D view</h2>'
            '<div class="toolbar"><label>colour by <select id="colour-by">' + options + '</select></label> '
            '<label><input type="checkbox" id="show-edges"> element edges</label> '
            '<label><input type="checkbox" id="show-markers" checked> repair markers</label> '
            '<button id="reset-view" type="button">whole model</button> '
            '<span class="hint">drag: rotate; right-drag or shift-drag: pan; wheel: zoom; click: pick</span></div>'
            '<div class="view-wrap"><canvas id="view" width="960" height="560"></canvas>'
            '<div id="legend"></div><div id="info">click an element</div></div>'
            '<p id="view-status">loading the mesh...</p></section>')


def _summary(report: dict, problems: list[dict]) -> str:
    scores = report.get("scores") or {}
    q = scores.get("quality") or {}
    ref = reference_figures(report.get("model"))
    fullquad = ((report.get("fullquad") or {}).get("quality")) or None
    head = (["measure", "value"] + (["full-quad mesh"] if fullquad else []) + ["target"]
            + (["seed paper Table 1", "Table 2"] if ref else []) + ["what it is"])
    rows = []
    for m in PAPER:
        target = TARGETS.get(m.key)
        target_text = f"{target[0]} {target[1]:g}" if target else "-"
        if m.key == "n_elements" and ref:
            target_text = f"<= {MAX_ELEMENTS_FACTOR * ref['table1']['n_elements']:,.0f}"
        row = ([escape(m.label), m.format(q.get(m.key))] + ([m.format(fullquad.get(m.key))] if fullquad else [])
               + [escape(target_text)])
        if ref:
            row += [_fmt(ref["table1"][m.key], 2 if m.key == "delta" else 0),
                    _fmt(ref["table2"][m.key], 2 if m.key == "delta" else 1 if m.key == "tau" else 0)]
        rows.append(row + [escape(m.description)])
    paper = _table(head, rows, "summary paper", [f'data-measure="{m.key}"' for m in PAPER])

    rule_rows = [
        ("quads with an angle outside 45-135 deg (folded included)", q.get("quads_angle_out_of_45_135"), "0"),
        ("quads with aspect ratio above 3", q.get("quads_aspect_over_3"), "0"),
        ("triangles with aspect ratio above 5", q.get("trias_aspect_over_5"), "0"),
        ("quads warped above 10 deg", q.get("quads_warp_over_10"), "0"),
        ("elements breaking a class rule", q.get("n_rule_violations"), "0"),
        ("smallest angle, deg", q.get("min_angle_deg"), ">= 10"),
        ("largest angle, deg", q.get("max_angle_deg"), "<= 170"),
        ("largest quad aspect ratio", q.get("max_quad_aspect"), "<= 3 (hard limit 10)"),
        ("largest triangle aspect ratio", q.get("max_tria_aspect"), "<= 5 (hard limit 10)"),
        ("largest warp, deg", q.get("max_warp_deg"), "<= 10"),
    ]
    conformity = scores.get("conformity") or {}
    webs = scores.get("webs") or {}
    rule_rows += [
        ("hanging nodes", conformity.get("hanging_nodes"), "0"),
        ("duplicate nodes", conformity.get("duplicate_nodes"), "0"),
        ("beam nodes not on shell nodes", conformity.get("beams_off_shell_nodes"), "0"),
        ("web edges off their fixed divisions", webs.get("violations"), "0"),
        ("triangles on webs", scores.get("triangles_on_webs"), "as few as possible"),
    ]
    rules = _table(["class rule", "value", "limit"], [[escape(a), _fmt(b), escape(c)] for a, b, c in rule_rows],
                   "summary")

    cs = scores.get("web_cross_sections") or {}
    outside = scores.get("web_cross_sections_outside_openings") or {}
    web_rows = []
    if cs.get("cross_sections"):
        web_rows = [
            ["lines across a web's height (nine per web)", _fmt(cs.get("cross_sections")),
             _fmt(outside.get("cross_sections"))],
            [f"of them exactly {cs.get('rule')} elements across", _fmt(cs.get("exact")), _fmt(outside.get("exact"))],
            ["webs exactly across everywhere", f"{_fmt(cs.get('webs_exact_everywhere'))} of {_fmt(cs.get('webs'))}",
             f"{_fmt(outside.get('webs_exact_everywhere'))} of {_fmt(outside.get('webs'))}"],
            ["most elements across", _fmt(cs.get("max_across")), _fmt(outside.get("max_across"))],
            ["counts (elements across: lines)", escape(", ".join(f"{k}: {v}" for k, v in
                                                                 sorted((cs.get("histogram") or {}).items(),
                                                                        key=lambda kv: int(kv[0])))), ""],
        ]
    webs_table = _table(["web cross-sections", "all lines", "outside the openings' bands"], web_rows, "summary")
    off = outside.get("webs_off_rule") or []
    off_text = ("".join(f"<li>web {escape(str(w['web']))}: {escape(' '.join(str(c) for c in w['counts']))}</li>"
                        for w in off[:50]) if off else "<li>none</li>")
    points = scores.get("response_points") or {}
    not_nodes = points.get("not_nodes") or []
    problem_rows = [[f'<button type="button" class="show-problem" data-problem="{k}">show</button>',
                     escape(item["text"]), escape(", ".join(f"{c:.0f}" for c in item["xyz"]))]
                    for k, item in enumerate(problems)]
    problem_table = (_table(["", "found in the mesh", "where (mm)"], problem_rows, "problems") if problems
                     else "<p>no hanging node, every response point a mesh node.</p>")
    return ('<section id="summary"><h2>Summary</h2><div class="cols"><div>' + paper + rules + '</div><div>'
            + webs_table + f'<h3>webs off the rule outside the openings\' bands</h3><ul class="short">{off_text}</ul>'
            f'<p>response points: {_fmt(points.get("total"))}, not mesh nodes: {_fmt(len(not_nodes))}'
            + (f" ({escape(', '.join(str(p) for p in not_nodes[:20]))})" if not_nodes else "") + "</p>"
            + f"<h3>hanging nodes and response points off the mesh (markers in the view)</h3>{problem_table}"
            "</div></div></section>")


PLATE_COLUMNS = ["plate", "kind", "thickness", "elements", "quads", "trias", "eta_bar", "worst element",
                 "violations"]


def _plates_table(rows: list[dict]) -> str:
    cells, attrs = [], []
    for r in rows:
        worst = r["worst"]
        worst_text = (f'{worst["element"]} ({_fmt(worst["min_angle_deg"])} deg, ar {_fmt(worst["aspect_ratio"], 2)})'
                      if worst else "-")
        plate = escape(str(r["plate"])) + (f' <small>with {escape(", ".join(map(str, r["shared_with"])))}</small>'
                                           if r["shared_with"] else "")
        cells.append([plate, escape(r["kind"]), _fmt(r["thickness"]), _fmt(r["elements"]), _fmt(r["quads"]),
                      _fmt(r["trias"]), _fmt(r["eta_bar"]), worst_text, _fmt(r["violations"])])
        sort_keys = [r["plate"], r["kind"], r["thickness"], r["elements"], r["quads"], r["trias"], r["eta_bar"],
                     worst["min_angle_deg"] if worst else None, r["violations"]]
        attrs.append(f'data-plate="{r["plate"]}" data-groups="{" ".join(map(str, r["groups"]))}" '
                     f'data-keys="{escape(json.dumps(sort_keys, separators=(",", ":")))}"')
    table = _table(PLATE_COLUMNS, cells, "plates", attrs)
    return ('<section id="plates-section"><h2>Plates</h2><p><label>filter <input id="plate-filter" type="search" '
            'placeholder="plate id, kind, or e.g. eta_bar<90, violations>0"></label> '
            f'<span id="plate-count">{len(rows):,} plates</span>; click a heading to sort, a row to show the plate.'
            f'</p><div class="scroll">{table}</div></section>')


def _plots(quality: dict, n_quads: int, rows: list[dict]) -> str:
    eta = quality["eta"][:n_quads]
    aspect = quality["aspect_ratio"]
    figures = [
        plots.histogram("eta of the quads", "eta", np.linspace(0, 1, 21), [("quads", eta)],
                        [(0.5, "0.5: an angle at 45 or 135")]),
        plots.histogram("aspect ratio", "longest / shortest edge", np.linspace(1, 10, 37),
                        [("quads", aspect[:n_quads]), ("triangles", aspect[n_quads:])],
                        [(3, "3 quads"), (5, "5 triangles")], overflow="and above"),
        plots.histogram("angles of each element", "deg", np.linspace(0, 180, 37),
                        [("smallest", quality["min_angle_deg"]), ("largest", quality["max_angle_deg"])],
                        [(10, "10"), (45, "45"), (135, "135"), (170, "170")]),
        plots.sorted_plates(rows, TARGETS["eta_bar"][1]),
    ]
    return '<section id="plots"><h2>Plots</h2><div class="plots">' + "".join(figures) + "</div></section>"


def _worst_tables(worst: dict) -> str:
    out = ['<section id="worst"><h2>Worst elements</h2><div class="cols">']
    for key, title in (("by_angle", "by smallest angle"), ("by_aspect", "by aspect ratio")):
        cells, attrs = [], []
        for e in worst[key]:
            cells.append([f'<button type="button" class="show-element" data-element="{e["index"]}">show</button>',
                          _fmt(e["element"]), e["kind"], escape(e["plate"]), _fmt(e["min_angle_deg"]),
                          _fmt(e["max_angle_deg"]), _fmt(e["aspect_ratio"], 2), _fmt(e["eta"], 3),
                          escape(", ".join(e["rules"]) or "-")])
            attrs.append(f'data-element="{e["index"]}"')
        out.append(f"<div><h3>{title}</h3>" + _table(
            ["", "element", "kind", "plate", "min angle", "max angle", "aspect", "eta", "rules broken"],
            cells, "worst", attrs) + "</div>")
    out.append("</div></section>")
    return "".join(out)


def _repair_table(items: list[dict], repair: dict | None) -> str:
    if repair is None:
        return ('<section id="repair"><h2>Repair</h2><p>no repair report in this folder '
                '(repair-report.json sits beside the mesh after <code>shipcad run</code>).</p></section>')
    cells, attrs = [], []
    for k, item in enumerate(items):
        button = (f'<button type="button" class="show-marker" data-marker="{k}">show</button>'
                  if item["xyz"] else "")
        where = ", ".join(f"{c:.0f}" for c in item["xyz"]) if item["xyz"] else "-"
        cells.append([button, escape(item["type"]), escape(item["text"]), escape(where)])
        attrs.append(f'data-marker="{k}"')
    area = repair.get("area") or {}
    note = ""
    if area:
        note = (f"<p>area: input {_fmt(area.get('input_mm2', 0) / 1e6, 3)} m2, output "
                f"{_fmt(area.get('output_mm2', 0) / 1e6, 3)} m2 (relative {_fmt(area.get('relative_error'), 6)}).</p>")
    return (f'<section id="repair"><h2>Repair</h2>{note}<p>{len(items):,} fixes and warnings; '
            'those with a position are markers in the view.</p><div class="scroll">'
            + _table(["", "what", "entities and detail", "where (mm)"], cells, "repair", attrs) + "</div></section>")
