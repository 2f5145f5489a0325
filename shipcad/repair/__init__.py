"""The repair stage: a Model in, one clean BREP + manifest + report out.

The geometry kernel is loaded only when `repair` or `Repaired` is first asked for, so
that `validate` can use the kernel-free steps (snap, duplicates) without its import cost.
"""

__all__ = ["Repaired", "repair"]


def __getattr__(name):
    if name in __all__:
        from . import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
