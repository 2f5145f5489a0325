"""`shipcad batch INPUT... -o DIR`: many models through `run`, each in its own worker process."""
from __future__ import annotations

from .common import add_common


def add(sub) -> None:
    from ..cli_batch import add_batch_command

    add_batch_command(sub, add_common)
