"""The repair stage: a Model in, one clean BREP + manifest + report out."""
from .pipeline import Repaired, repair

__all__ = ["Repaired", "repair"]
