"""How many elements a size will make, known before any meshing.

An absurd size (1e-6 mm on a ship) would mesh until the machine runs out of memory;
the estimate lets the caller refuse it at once. It counts square elements of the
face's target size over its area, the way the backends size faces (per-face
targets from the manifest, scaled when a global size overrides the manifest's
target). It errs high: web strips get one element across however thin they are.
"""
from __future__ import annotations

import math

from .manifest import Manifest, ReceivedManifest, summary

DEFAULT_MAX_ELEMENTS = 4_000_000
"""What a 24 GB machine meshes, scores and exports with room to spare (gmsh's 2D
meshing takes about 2 kB an element at its peak, our arrays and writers less)."""


def elements_for_area(area_mm2: float, size_mm: float) -> int:
    """Square elements of edge `size_mm` that cover `area_mm2` (at least 1 for any area)."""
    if not size_mm > 0 or not math.isfinite(size_mm):
        raise ValueError(f"element size {size_mm!r} must be a positive number")
    if area_mm2 <= 0:
        return 0
    return max(1, math.ceil(area_mm2 / (size_mm * size_mm)))


def estimate_elements(manifest: "Manifest | ReceivedManifest", size: float | None = None) -> int:
    """Elements the mesh of `manifest` will have, with `size` (mm) as the global target
    (None: the manifest's own per-face targets)."""
    counted = manifest.summary if isinstance(manifest, ReceivedManifest) else summary(manifest)  # not read yet: its summary
    target = float(counted.target_size or 0.0)
    scale = size / target if size and target > 0 else 1.0
    total = 0
    for area, face_target in counted.face_sizes:
        base = face_target or target
        face_size = base * scale if base else size
        if face_size:
            total += elements_for_area(area, face_size)
    return total


def over_budget(estimate: int, max_elements: int | None) -> bool:
    return max_elements is not None and estimate > max_elements
