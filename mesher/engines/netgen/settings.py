"""`NetgenSettings`: everything the netgen backend can be told, typed, each default defined once.

Built from `MeshOptions.extra` by `NetgenSettings.with_extra`: plan settings by name
(`mesher.plan.PlanSettings`) and this engine's knobs by name; any other name is refused.
The settings cross into the worker process as plain JSON (`to_json` / `from_json`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from ...plan import PlanSettings
from ..base import SettingsError


@dataclass(frozen=True)
class NetgenSettings:
    plan: PlanSettings = field(default_factory=PlanSettings)
    grading: float = 0.3
    """netgen's mesh grading: how fast the local size may change (0..1)."""
    optsteps2d: int = 3
    """netgen's 2D optimisation steps."""
    segments_per_edge: float = 0.2
    """netgen's segmentsperedge: the local size near an edge is at most its length / this."""
    curvature_safety: float = 0.5
    """netgen's curvaturesafety: segments per curvature radius on curved edges."""
    close_edge_factor: float | None = None
    """netgen's closeedgefac (refine where edges come close); None: off, since it would
    put more than one element across web strips, whose heights the plan fixes."""
    structured: bool = True
    """The plan's structured faces meshed as grids on netgen's side nodes by the adapter
    (netgen has no transfinite meshing); False: netgen meshes them free."""
    divide_all_edges: bool = False
    """Every edge the plan leaves free divided for the plan's sizes at its ends (as gmsh's
    1D mesh does). Off by default: netgen then divides those edges from its own local
    size, which on W1 gave no hanging nodes where this gave 3 (slivers at 0.03 mm edges)."""
    timeout: float = 1800.0
    """Seconds the worker process may take before it is killed (bad for a model: a
    `MeshingError` names the limit)."""

    def with_extra(self, extra: dict[str, Any]) -> "NetgenSettings":
        """These settings with `extra` (name -> value) put in; unknown names refused."""
        plan_names = {f.name for f in fields(PlanSettings)}
        knob_names = {f.name for f in fields(self)} - {"plan"}
        plan_values, knobs = {}, {}
        for name, value in extra.items():
            if name in plan_names:
                plan_values[name] = value
            elif name in knob_names:
                knobs[name] = _knob(name, value)
            else:
                known = sorted(plan_names | knob_names)
                raise SettingsError(f"unknown netgen setting {name!r} (known: {', '.join(known)})")
        return replace(self, plan=self.plan.replace_from(plan_values), **knobs)

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(data: dict) -> "NetgenSettings":
        data = dict(data)
        return NetgenSettings(plan=PlanSettings(**data.pop("plan")), **data)


PRESET = NetgenSettings()


def _knob(name: str, value: Any) -> Any:
    if name in ("divide_all_edges", "structured"):
        if not isinstance(value, bool):
            raise SettingsError(f"netgen setting {name}={value!r} must be true or false")
        return value
    if name == "close_edge_factor" and value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SettingsError(f"netgen setting {name}={value!r} must be a number")
    if name == "optsteps2d":
        if int(value) != value or value < 0:
            raise SettingsError(f"netgen setting optsteps2d={value!r} must be a whole number >= 0")
        return int(value)
    if name == "grading" and not 0 < value <= 1:
        raise SettingsError(f"netgen setting grading={value!r} must be in (0, 1]")
    if name in ("timeout", "close_edge_factor", "segments_per_edge", "curvature_safety") and not value > 0:
        raise SettingsError(f"netgen setting {name}={value!r} must be positive")
    return float(value)
