"""Mesh a repaired folder (geometry.brep + manifest.json) with one backend."""
from __future__ import annotations

from pathlib import Path

from . import manifest as _manifest
from .backends import DEFAULT_BACKEND, BrepError, MeshOptions, MeshResult, Progress, check_options
from .isolated import DEFAULT_MEMORY_LIMIT_MB, Worker, check_backend_name, mesh_checked, mesh_isolated


def folder_geometry(folder: Path, man: _manifest.Manifest) -> Path:
    """The folder's own BREP file the manifest names (never a file elsewhere)."""
    _manifest.check_geometry_name(man.geometry)
    brep = folder / man.geometry
    try:
        inside = brep.resolve().parent == folder.resolve()
    except (OSError, RuntimeError):  # a symlink loop
        inside = False
    if not inside:
        raise _manifest.ManifestError(f"geometry {man.geometry!r} leads outside the folder {folder}")
    return brep


def mesh_folder(
    folder_or_brep,
    manifest_path=None,
    backend: str = DEFAULT_BACKEND,
    size: float | None = None,
    progress: Progress | None = None,
    threads: int = 1,
    extra: dict | None = None,
    *,
    isolated: bool = True,
    timeout: float | None = None,
    memory_limit_mb: int | None = DEFAULT_MEMORY_LIMIT_MB,
    jobs: int | None = None,
    manifest: _manifest.Manifest | None = None,
    worker: Worker | None = None,
    export: tuple[str, tuple[str, ...]] | None = None,
) -> MeshResult:
    """Mesh ``folder/geometry.brep`` described by ``folder/manifest.json``
    (or a BREP path and its manifest). The BREP is checked first: complete, valid, and
    the one the manifest describes.

    ``isolated`` (default): the check and the meshing run in a child process
    (`mesher.isolated`), stopped after ``timeout`` seconds (None: no limit) and capped
    at ``memory_limit_mb`` of address space (None or 0: no cap); otherwise in this
    process, without either limit.

    Raises `ManifestError` (the manifest), `BadInputError` (the BREP, or the BREP and
    manifest disagree) or another `MeshingError` (the meshing failed, crashed, ran out
    of time or memory), all with a one-line message.

    ``jobs``: processes meshing face groups at once (None: the cores available); the
    mesh does not depend on it.

    ``manifest``: the folder's manifest already read (reading a large one takes seconds).

    ``worker``: the meshing process to use when ``isolated``, started ahead
    (`mesher.isolated.start_worker`; its starter closes it too, in case this fails first);
    ``export``: (folder, formats) of mesh files the worker writes after its result, while
    the caller goes on (`mesher.isolated.mesh_isolated`; only with a ``worker``)."""
    p = Path(folder_or_brep)
    if p.is_dir():
        man = manifest or _manifest.read(Path(manifest_path) if manifest_path else p / "manifest.json")
        brep = folder_geometry(p, man)
    else:
        man = manifest or _manifest.read(Path(manifest_path) if manifest_path else p.parent / "manifest.json")
        brep = p
    check_backend_name(backend)
    options = MeshOptions(size=size, threads=threads, jobs=jobs, progress=progress, extra=dict(extra or {}))
    check_options(backend, options)
    if not brep.is_file():
        raise BrepError(f"{brep}: no such BREP file")
    if not isolated:
        return mesh_checked(brep, man, backend, options)
    return mesh_isolated(brep, man, backend, options, timeout=timeout, memory_limit_mb=memory_limit_mb,
                         worker=worker, export=export if worker is not None else None)
