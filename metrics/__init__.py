"""metrics: pure-numpy scoring of shell meshes (imports neither shipcad nor mesher).

The names below are loaded from their module on first use (PEP 562), so that a
caller of one measure (the repair's `quad_eta`) does not load meshio, which only
reading and scoring mesh files need.
"""
from __future__ import annotations

import importlib

_HOMES = {
    "per_group": "breakdown",
    "check_conformity": "conformity",
    "aspect_ratio": "quality",
    "is_folded": "quality",
    "quad_angles": "quality",
    "quad_eta": "quality",
    "quality_summary": "quality",
    "tria_angles": "quality",
    "warping": "quality",
    "worst_elements": "quality",
    "MeshReadError": "score",
    "format_summary": "score",
    "score_file": "score",
    "score_mesh": "score",
    "to_jsonable": "jsonable",
    "WebSelection": "web_groups",
    "web_cross_sections": "webs",
}

__all__ = sorted(_HOMES)


_MODULES = ("arrays", "breakdown", "conformity", "elements", "jsonable", "measures", "msh_reader", "quality", "score",
            "vtu_guard", "web_groups", "webs")


def __getattr__(name: str):
    if name in _MODULES:  # `metrics.conformity.shell_edges` after a plain `import metrics`
        return importlib.import_module(f".{name}", __name__)
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'metrics' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{home}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
