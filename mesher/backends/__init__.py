"""Meshing backends by name: BREP + manifest -> `ShellMesh`.

A backend is a function ``mesh(brep_path, manifest, options) -> MeshResult``.
The registry `BACKENDS` maps its name to it:

- ``gmsh-pp`` (default): gmsh's Packing of Parallelograms (Mesh.Algorithm 9)
  with simple recombination during meshing, web strips as transfinite
  n x 1 quad strips;
- ``gmsh-qqs``: gmsh's quasi-structured quad algorithm (Mesh.Algorithm 11),
  the same import and plan, for comparison;
- ``netgen``: netgen's quad-dominated surface mesher (the `netgen` extra), the same
  plan, in a worker process of its own (netgen brings its own OpenCASCADE).

Each backend is an engine (`mesher.engines`) with a preset of its settings; the
engine applies the engine-independent `mesher.plan.MeshPlan`. Backends never
import `shipcad` (they read only the BREP and its manifest).
"""
from __future__ import annotations

from typing import Callable

from ..engines.base import (
    BadInputError,
    Backend,
    BrepError,
    EntityMatchError,
    GeometryMismatchError,
    MesherCrashError,
    MeshingError,
    MeshMemoryError,
    MeshOptions,
    MeshResult,
    MeshTimeoutError,
    Progress,
    SettingsError,
)


def _gmsh_pp(brep_path, manifest, options=None):
    from ..engines.gmsh import mesh_pp

    return mesh_pp(brep_path, manifest, options)


def _gmsh_qqs(brep_path, manifest, options=None):
    from ..engines.gmsh import mesh_qqs

    return mesh_qqs(brep_path, manifest, options)


def _netgen(brep_path, manifest, options=None):
    from ..engines.netgen import mesh_netgen

    return mesh_netgen(brep_path, manifest, options)


BACKENDS: dict[str, Backend] = {"gmsh-pp": _gmsh_pp, "gmsh-qqs": _gmsh_qqs, "netgen": _netgen}
DEFAULT_BACKEND = "gmsh-pp"


def _gmsh_settings_modules():
    """The modules the gmsh engines' option checks use (not gmsh itself)."""
    from ..engines.gmsh import settings
    from ..engines.gmsh.run import settings_of

    return settings, settings_of


def _gmsh_settings_check(preset: str):
    def check(options: MeshOptions) -> None:
        settings, settings_of = _gmsh_settings_modules()
        settings_of(options, getattr(settings, preset))

    check.load = _gmsh_settings_modules
    return check


OPTION_CHECKS: dict[str, Callable[[MeshOptions], None]] = {
    "gmsh-pp": _gmsh_settings_check("PP"),
    "gmsh-qqs": _gmsh_settings_check("QQS"),
}
"""Backend name -> a check of its options that raises `SettingsError` before any work
(the caller's process, not the engine's: an unknown setting is refused at once)."""


def load_option_check(name: str) -> None:
    """Load what `check_options(name, ...)` imports (each check's `load`), for a process
    that waits for something else meanwhile."""
    load = getattr(OPTION_CHECKS.get(name), "load", None)
    if load is not None:
        load()


def check_options(name: str, options: MeshOptions) -> None:
    check = OPTION_CHECKS.get(name)
    if check is not None:
        check(options)


def get_backend(name: str) -> Backend:
    try:
        return BACKENDS[name]
    except KeyError:
        raise MeshingError(f"unknown backend {name!r} (known: {', '.join(sorted(BACKENDS))})") from None


__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "Backend",
    "BadInputError",
    "BrepError",
    "EntityMatchError",
    "GeometryMismatchError",
    "MeshMemoryError",
    "MeshTimeoutError",
    "MesherCrashError",
    "MeshOptions",
    "MeshResult",
    "MeshingError",
    "OPTION_CHECKS",
    "Progress",
    "SettingsError",
    "check_options",
    "get_backend",
]
