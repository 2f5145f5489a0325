"""A large object sent through a pipe with its arrays apart (`send`, `receive`).

`Connection.send` pickles the whole object into one bytes string, which the sender
holds beside the object and the receiver holds beside the object it rebuilds: on the
30 x 30 grid the mesh result made the meshing worker and the caller each hold it twice
at the moment of the hand-over, the run's peak. Pickle protocol 5 gives the arrays'
memory out of band instead: the sender writes them from where they are, and the
receiver reads each into a buffer the rebuilt array then uses as it is.
"""
from __future__ import annotations

import pickle
from multiprocessing.connection import Connection

SUFFIX = "+buffers"


def send(conn: Connection, kind: str, obj) -> None:
    """Send `(kind, obj)`, `obj`'s contiguous arrays apart from the rest."""
    buffers: list[pickle.PickleBuffer] = []
    head = pickle.dumps(obj, protocol=5, buffer_callback=buffers.append)
    views = [b.raw() for b in buffers]
    conn.send((kind + SUFFIX, len(head), [v.nbytes for v in views]))
    conn.send_bytes(head)
    for view in views:
        conn.send_bytes(view)


def is_announcement(message) -> bool:
    return isinstance(message, tuple) and len(message) == 3 and isinstance(message[0], str) \
        and message[0].endswith(SUFFIX)


def receive(conn: Connection, announcement) -> tuple[str, object]:
    """What `send` sent, after its first message `announcement`: `(kind, obj)`, the arrays
    writable, in buffers of their own."""
    kind, head_size, sizes = announcement
    head = conn.recv_bytes(head_size)
    buffers = []
    for size in sizes:
        buffer = bytearray(size)
        if size:
            conn.recv_bytes_into(buffer)
        else:
            conn.recv_bytes()
        buffers.append(buffer)
    return kind[: -len(SUFFIX)], pickle.loads(head, buffers=buffers)
