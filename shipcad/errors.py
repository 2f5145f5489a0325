"""Typed errors. Messages name the offending entity and field, on one line."""
from __future__ import annotations


class ShipcadError(Exception):
    """Base of every error this package raises on purpose."""

    exit_code = 1


class InputError(ShipcadError):
    """The input is malformed: the command exits 2 and writes nothing.

    >>> str(InputError("corner point 204 does not exist", entity="plate 17"))
    'plate 17: corner point 204 does not exist'
    """

    exit_code = 2

    def __init__(self, message: str, entity: str | None = None):
        self.entity = entity
        self.detail = message
        super().__init__(f"{entity}: {message}" if entity else message)


class GeometryError(ShipcadError):
    """A geometry-kernel operation failed; names the stage and the entities."""

    exit_code = 1
