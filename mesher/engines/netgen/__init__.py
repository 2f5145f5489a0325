"""The netgen engine (`netgen-mesher` on PyPI, the `netgen` extra): applies a
`mesher.plan.MeshPlan` with netgen's quad-dominated surface mesher.

netgen brings its own OpenCASCADE, which must not be loaded in a process that has
OCP loaded, so every run meshes in a worker process of its own:

- `run`: the parent side: settings, the worker process (timeout, one-line errors),
  the worker's arrays through the shared builder `mesher.build`;
- `worker`: the child side: the BREP read by netgen, matched, planned, meshed;
- `match`: netgen's entities <-> manifest indices and the `Topology` (numpy only);
- `structured`: the plan's structured faces as grids on netgen's side nodes (numpy only);
- `settings`: `NetgenSettings` (one typed dataclass).

What netgen takes of the plan: the global size, per-face maxh, the local size at
every vertex, every planned division (the web rule, the structured faces' counts) as
a fixed partition of its edge, and the embedded edges and vertices (netgen meshes a
face's INTERNAL edges and vertices). netgen has no transfinite meshing, so the
adapter grids the plan's structured faces itself on netgen's side nodes
(`structured`); per-face algorithm classes it cannot take. The result's messages say
what was not kept and its stats record it (`faces_structured`, `web_rule_violations`,
`web_strips_one_across`).
"""
from __future__ import annotations

import subprocess
import sys
from functools import lru_cache

from ..base import MeshOptions, MeshResult
from .settings import NetgenSettings

__all__ = ["NetgenSettings", "available", "mesh_netgen"]


def mesh_netgen(brep_path, manifest, options: MeshOptions | None = None) -> MeshResult:
    from .run import run

    return run(brep_path, manifest, options)


@lru_cache(maxsize=1)
def available() -> bool:
    """Whether netgen-mesher imports (checked in a child: it must not share this process with OCP)."""
    try:
        proc = subprocess.run([sys.executable, "-c", "import netgen.occ, netgen.meshing"],
                              capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0
