"""Edges of the repaired BREP shorter than the modelling tolerance.

The repair closes slips up to the tolerance, so an edge shorter than it is rarely a
real feature: it is where two pieces met almost but not quite (a slanted plate against
a flange strip), and the mesher has to put a sliver element on it. They are reported
(in the repair report and as warnings, with place and plates) so that they can be
found, until the repair removes them.
"""
from __future__ import annotations

from mesher.manifest import Manifest

SHOWN = 10
"""Warnings name this many, shortest first; the report lists them all."""


def short_edges(manifest: Manifest, tolerance: float) -> list[dict]:
    """Every edge shorter than `tolerance`, shortest first (ties by index)."""
    found = [e for e in manifest.edges if e.length < tolerance]
    found.sort(key=lambda e: (e.length, e.index))
    return [{"edge": e.index, "length_mm": round(e.length, 6), "midpoint": [round(c, 3) for c in e.midpoint],
             "sources": [f"{s.kind} {s.id}" for s in e.sources], "roles": list(e.roles)} for e in found]


def short_edge_warnings(edges: list[dict], tolerance: float, label=lambda entity: entity) -> list[str]:
    out = []
    for e in edges[:SHOWN]:
        where = ", ".join(f"{v:.0f}" for v in e["midpoint"])
        of = ", ".join(label(s) for s in e["sources"]) or "no source"
        out.append(f"edge {e['edge']} ({of}): {e['length_mm']:.3g} mm long, below the {tolerance:g} mm tolerance, "
                   f"at ({where}): an element there will be a sliver")
    if len(edges) > SHOWN:
        out.append(f"... {len(edges) - SHOWN} more edges below the tolerance (repair-report.json short_edges)")
    return out
