"""`GmshSettings`: everything a gmsh backend can be told, typed, each default defined once.

Built from `MeshOptions.extra` by `GmshSettings.with_extra`: plan settings by name
(`mesher.plan.PlanSettings`), this engine's knobs by name, and gmsh options by their
gmsh name ("Mesh.Smoothing": 5). Any other name is refused.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

from ...plan import PlanSettings
from ..base import SettingsError

PP_OPTIONS = {
    "Mesh.Algorithm": 9,
    "Mesh.RecombineAll": 1,
    "Mesh.RecombinationAlgorithm": 0,
    "Mesh.MeshSizeFromCurvature": 0,
    "Mesh.MeshSizeExtendFromBoundary": 1,
    "Mesh.MeshSizeFromPoints": 1,
    "Mesh.Smoothing": 1,
    "Mesh.Optimize": 0,
    "Mesh.RecombineOptimizeTopology": 5,
}
"""The gmsh options of gmsh-pp (Packing of Parallelograms, simple recombination)."""

GMSH_OPTION_PREFIXES = ("Mesh.", "General.", "Geometry.")

PP_FACE_LIMIT = 2000
"""Above this many faces meshed all at once, Packing of Parallelograms is not used: its cross fields
took 8 GB on a 7,500-face model (grid 15 x 15) and more than 24 GB on 29,000 faces,
where Frontal-Delaunay for quads meshes the same model in 0.3 GB."""

_KNOBS = ("grouped", "transfinite_here", "even_boundaries", "algorithm_1d", "algorithm_free", "algorithm_web", "algorithm_skewed", "optimize", "optimize_iter")


@dataclass(frozen=True)
class GmshSettings:
    plan: PlanSettings = field(default_factory=PlanSettings)
    options: dict[str, Any] = field(default_factory=lambda: dict(PP_OPTIONS))
    """The backend's gmsh options."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """The caller's gmsh options (over `options`; "Mesh.Algorithm" here also turns
    off the switch away from PP on large models)."""
    grouped: int = 1
    """1: the faces are meshed in groups in child processes after the curves
    (`groups`), 0: all at once in this process; options that need the whole model
    (`generate.groups_allowed`) mesh all at once anyway."""
    transfinite_here: int = 1
    """1: the structured faces on planes, where the faces are meshed in groups, are meshed
    in the meshing process from the curves' nodes by the same transfinite interpolation
    as gmsh's (`direct`: the same grids, without a gmsh model of their own); 0: by gmsh,
    in face groups of their own."""
    even_boundaries: int = 0
    """1: faces meshed in groups whose boundary segment count is odd get one more
    segment on a free edge (`mesher.plan.parity`); 0 (default): the counts as gmsh made
    them. Measured on G2 it made things worse (tau 97.95 -> 96.72, 172 -> 280 triangles,
    delta 0.54 -> 1.07): gmsh's recombination leaves triangles for other reasons, and
    the edge given a segment loses its size grading. On W1 it removed 36 triangles but
    cost 1.6 points of eta_bar. So it is off unless asked for."""
    algorithm_1d: int | None = 6
    """gmsh 1D algorithm (Mesh.Algorithm while meshing curves; None: the 2D one)."""
    algorithm_free: int | None = 8
    """2D algorithm of the faces left unstructured (8: Frontal-Delaunay for quads);
    None or 9: the global one (PP per face needs the global cross field)."""
    algorithm_web: int | None = None
    """2D algorithm of web strips left unstructured (None: the global one)."""
    algorithm_skewed: int | None = None
    """2D algorithm of unstructured faces with a poor outline (None: `algorithm_free`)."""
    optimize: tuple[str, ...] = ()
    """gmsh.model.mesh.optimize methods run after meshing ("Relocate2D" breaks
    conformity on warped faces, "Laplace2D" gains nothing)."""
    optimize_iter: int = 1

    def with_extra(self, extra: dict[str, Any]) -> "GmshSettings":
        """These settings with `extra` (name -> value) put in; unknown names refused."""
        plan_names = {f.name for f in fields(PlanSettings)}
        plan_values, knobs, overrides = {}, {}, dict(self.overrides)
        for name, value in extra.items():
            if name in plan_names:
                plan_values[name] = value
            elif name in _KNOBS:
                knobs[name] = _knob(name, value)
            elif isinstance(name, str) and name.startswith(GMSH_OPTION_PREFIXES):
                if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                    raise SettingsError(f"gmsh option {name}={value!r} must be a number or a string")
                overrides[name] = value
            else:
                known = sorted(plan_names | set(_KNOBS))
                raise SettingsError(f"unknown gmsh setting {name!r} (known: {', '.join(known)}, "
                                    f"or a gmsh option such as 'Mesh.Smoothing')")
        return replace(self, plan=self.plan.replace_from(plan_values), overrides=overrides, **knobs)

    def gmsh_options(self, n_faces: int, in_groups: bool = False) -> tuple[dict[str, Any], list[str]]:
        """The gmsh options to set for a model of `n_faces` faces, and a note when PP was
        swapped out (only when the faces are meshed all at once: in groups each child
        holds only its own faces' cross fields)."""
        opts = dict(self.options)
        notes = []
        if (opts.get("Mesh.Algorithm") == 9 and n_faces > PP_FACE_LIMIT and not in_groups
                and "Mesh.Algorithm" not in self.overrides):
            opts["Mesh.Algorithm"] = 8
            notes.append(f"{n_faces} faces: Frontal-Delaunay for quads instead of Packing of "
                         f"Parallelograms, whose global cross field needs many GB on models this large")
        opts.update(self.overrides)
        return opts, notes

    def reported(self, opts: dict[str, Any]) -> dict[str, Any]:
        """What the report lists as the gmsh options: the options set and the knobs
        (with structured_min_eta, which the report has always listed there)."""
        out = dict(opts)
        for name in ("grouped", "transfinite_here", "even_boundaries", "algorithm_1d", "algorithm_free", "algorithm_web", "algorithm_skewed"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        if self.optimize:
            out["optimize"] = list(self.optimize)
            out["optimize_iter"] = self.optimize_iter
        out["structured_min_eta"] = self.plan.structured_min_eta
        return dict(sorted(out.items()))

    def algorithm_for(self, algorithm_class: str) -> int | None:
        """The gmsh 2D algorithm for a face of this plan class (None: leave it global)."""
        if algorithm_class == "web":
            a = self.algorithm_web
        elif algorithm_class == "skewed":
            a = self.algorithm_skewed if self.algorithm_skewed is not None else self.algorithm_free
        elif algorithm_class == "free":
            a = self.algorithm_free
        else:
            return None
        return None if a is None or int(a) == 9 else int(a)


PP = GmshSettings()
QQS = GmshSettings(options={**PP_OPTIONS, "Mesh.Algorithm": 11}, algorithm_free=None)
"""gmsh-qqs: every unstructured face quasi-structured."""


def _knob(name: str, value: Any) -> Any:
    if name == "optimize":
        if isinstance(value, str):
            return (value,)
        if value is None:
            return ()
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise SettingsError(f"setting optimize={value!r} must be a list of gmsh optimize method names")
        return tuple(value)
    if value is None and name != "optimize_iter":
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
        raise SettingsError(f"setting {name}={value!r} must be a whole number")
    return int(value)
