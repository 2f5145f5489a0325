"""Scores as plain JSON: a module of its own, without meshio, so that a caller that
scores a mesh it holds (`shipcad run`, `shipcad mesh`) loads no mesh reader."""
from __future__ import annotations

import math

import numpy as np


def to_jsonable(obj):
    """Convert a score dict (numpy arrays / scalars, int group keys) into
    plain JSON-serialisable Python (arrays -> lists, keys -> str, inf -> None)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
