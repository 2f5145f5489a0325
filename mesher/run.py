"""Mesh a repaired folder (geometry.brep + manifest.json) with one backend."""
from __future__ import annotations

from pathlib import Path

from . import manifest as _manifest
from .backends import DEFAULT_BACKEND, MeshingError, MeshOptions, MeshResult, Progress, get_backend


def mesh_folder(
    folder_or_brep,
    manifest_path=None,
    backend: str = DEFAULT_BACKEND,
    size: float | None = None,
    progress: Progress | None = None,
    threads: int = 1,
    extra: dict | None = None,
) -> MeshResult:
    """Mesh ``folder/geometry.brep`` described by ``folder/manifest.json``
    (or a BREP path and its manifest). Raises `ManifestError` / `MeshingError`
    with a one-line message."""
    p = Path(folder_or_brep)
    if p.is_dir():
        man_path = Path(manifest_path) if manifest_path else p / "manifest.json"
        man = _manifest.read(man_path)
        brep = p / man.geometry
    else:
        man_path = Path(manifest_path) if manifest_path else p.parent / "manifest.json"
        man = _manifest.read(man_path)
        brep = p
    if not brep.is_file():
        raise MeshingError(f"{brep}: no such BREP file")
    fn = get_backend(backend)
    return fn(brep, man, MeshOptions(size=size, threads=threads, progress=progress, extra=dict(extra or {})))
