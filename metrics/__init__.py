"""metrics: pure-numpy scoring of shell meshes (imports neither shipcad nor mesher)."""

from .breakdown import per_group
from .conformity import check_conformity
from .quality import (
    aspect_ratio,
    is_folded,
    quad_angles,
    quad_eta,
    quality_summary,
    tria_angles,
    warping,
    worst_elements,
)
from .score import MeshReadError, format_summary, score_file, score_mesh, to_jsonable
from .web_groups import WebSelection
from .webs import web_cross_sections

__all__ = [
    "MeshReadError",
    "WebSelection",
    "aspect_ratio",
    "check_conformity",
    "format_summary",
    "is_folded",
    "per_group",
    "quad_angles",
    "quad_eta",
    "quality_summary",
    "score_file",
    "score_mesh",
    "to_jsonable",
    "tria_angles",
    "warping",
    "web_cross_sections",
    "worst_elements",
]
