"""Meshing backends: BREP + manifest -> `ShellMesh`.

A backend is a function ``mesh(brep_path, manifest, options) -> MeshResult``.
The registry `BACKENDS` maps its name to it:

- ``gmsh-pp`` (default): gmsh's Packing of Parallelograms (Mesh.Algorithm 9)
  with simple recombination during meshing, web strips as transfinite
  n x 1 quad strips;
- ``gmsh-qqs``: gmsh's quasi-structured quad algorithm (Mesh.Algorithm 11),
  the same import and constraints, for comparison.

Backends never import `shipcad` (they read only the BREP and its manifest).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

from ..manifest import Manifest
from ..mesh import ShellMesh

Progress = Callable[[str, float], None]
"""progress(stage, fraction in [0, 1])."""


class MeshingError(RuntimeError):
    """Meshing failed; the message is one line."""


class EntityMatchError(MeshingError):
    """The BREP's entities cannot be matched to the manifest's."""


class BadInputError(MeshingError):
    """The files given to the mesher are not valid input (the caller's fault, not the
    mesher's): a BREP that is unreadable, truncated or invalid, or that its manifest
    does not describe."""


class BrepError(BadInputError):
    """The BREP is unreadable, truncated or not a valid shape."""


class GeometryMismatchError(BadInputError):
    """The manifest does not describe the BREP (counts, positions, areas, sources)."""


class MeshTimeoutError(MeshingError):
    """The meshing took longer than its time limit and was stopped."""


class MeshMemoryError(MeshingError):
    """The meshing ran out of memory (its cap, or the machine's) and was stopped."""


class MesherCrashError(MeshingError):
    """The mesher's process died (a signal in the native library)."""


@dataclass
class MeshOptions:
    size: float | None = None
    """Global target element size (overrides the size rule / manifest target)."""
    threads: int = 1
    """Threads for the 2D meshing (1 = deterministic)."""
    progress: Progress | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    """Backend specific settings (gmsh option overrides "Mesh.X": value, and
    the backend's own knobs, see the backend's docstring)."""


@dataclass
class MeshResult:
    mesh: ShellMesh
    stats: dict[str, Any] = field(default_factory=dict)
    """Timings (s), element counts, gmsh quality statistics, sizes used."""
    messages: list[str] = field(default_factory=list)
    """Warnings and notes (fallbacks taken, faces that could not be structured)."""
    backend: str = ""


class Backend(Protocol):
    def __call__(self, brep_path: str | Path, manifest: Manifest, options: MeshOptions | None = None) -> MeshResult:
        ...


def _gmsh_pp(brep_path, manifest, options=None):
    from .gmsh_pp import mesh

    return mesh(brep_path, manifest, options)


def _gmsh_qqs(brep_path, manifest, options=None):
    from .gmsh_qqs import mesh

    return mesh(brep_path, manifest, options)


BACKENDS: dict[str, Backend] = {"gmsh-pp": _gmsh_pp, "gmsh-qqs": _gmsh_qqs}
DEFAULT_BACKEND = "gmsh-pp"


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
    "Progress",
    "get_backend",
]
