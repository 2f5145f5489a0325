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
    close_edge_factor: float | None = None
    """netgen's closeedgefac (refine where edges come close); None: off, since it would
    put more than one element across web strips, whose heights the plan fixes."""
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
    if name in ("timeout", "close_edge_factor") and not value > 0:
        raise SettingsError(f"netgen setting {name}={value!r} must be positive")
    return float(value)
