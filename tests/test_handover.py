"""A large object through a pipe with its arrays apart (mesher.handover): the same object
comes out, its arrays writable and of their own; the meshing worker's result goes this
way (tests of mesh_folder compare its bytes)."""
from __future__ import annotations

import sys
from multiprocessing import Pipe
from pathlib import Path
from threading import Thread

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mesher import handover  # noqa: E402


def test_an_object_with_arrays_comes_out_the_same():
    rng = np.random.default_rng(3)
    obj = {"nodes": rng.random((50_000, 3)), "quads": rng.integers(0, 50_000, (40_000, 4)),
           "empty": np.zeros((0, 3)), "strided": np.arange(20)[::2], "text": "plate 17", "nested": [np.ones(3), 2]}
    reader, writer = Pipe(duplex=False)
    sender = Thread(target=handover.send, args=(writer, "result", obj))  # a pipe holds less than the arrays
    sender.start()
    announcement = reader.recv()
    assert handover.is_announcement(announcement) and len(announcement[2]) >= 2
    kind, out = handover.receive(reader, announcement)
    sender.join()
    assert kind == "result" and out["text"] == "plate 17" and out["nested"][1] == 2
    for name in ("nodes", "quads", "empty", "strided"):
        assert out[name].dtype == obj[name].dtype and np.array_equal(out[name], obj[name]), name
    out["nodes"][0, 0] = -1.0  # writable, and not the sender's memory
    assert obj["nodes"][0, 0] != -1.0
    assert not handover.is_announcement(("result", obj)) and not handover.is_announcement(("phase", "check"))
