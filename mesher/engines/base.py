"""What every engine shares: the options it is called with, the result it returns,
and its errors (all with one-line messages)."""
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
    """What the mesher was given is not valid input (the caller's fault, not the
    mesher's): a BREP that is unreadable, truncated or invalid, or that its manifest
    does not describe; a setting that is unknown or out of range."""


class SettingsError(BadInputError):
    """A meshing setting is unknown, of the wrong kind or out of range."""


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
    jobs: int | None = None
    """Processes meshing face groups at once (None: the cores available); the mesh
    does not depend on it."""
    progress: Progress | None = None
    busy_beside: Any = None
    """A process working beside the mesher on the same cores (`shipcad run`'s repair
    child writing the STEP), as a `mesher.resources.BusyBeside`: while it lives, one
    process fewer meshes face groups at once; the mesh does not depend on it."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Settings by name, parsed into the engine's typed settings (for gmsh
    `mesher.engines.gmsh.settings.GmshSettings`); unknown names are refused."""
    settings: Any = None
    """The engine's typed settings themselves (then `extra` must be empty)."""


@dataclass
class MeshResult:
    mesh: ShellMesh
    stats: dict[str, Any] = field(default_factory=dict)
    """Timings (s), element counts, engine quality statistics, sizes used."""
    messages: list[str] = field(default_factory=list)
    """Warnings and notes (fallbacks taken, faces that could not be structured)."""
    backend: str = ""


class Backend(Protocol):
    def __call__(self, brep_path: str | Path, manifest: Manifest, options: MeshOptions | None = None) -> MeshResult:
        ...


def engine_settings(options: MeshOptions, preset, engine: str):
    """An engine's typed settings for a run: `options.settings` as given (of the preset's
    type), or the preset with `options.extra` put in by name (unknown names refused)."""
    kind = type(preset)
    if options.settings is not None:
        if not isinstance(options.settings, kind):
            raise SettingsError(f"the {engine} engine takes {kind.__name__}, not {type(options.settings).__name__}")
        if options.extra:
            raise SettingsError(f"give the {engine} settings either as MeshOptions.settings or as extra, not both")
        return options.settings
    return preset.with_extra(options.extra)
