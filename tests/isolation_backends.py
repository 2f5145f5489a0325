"""Misbehaving mesher backends for tests/test_mesh_isolation.py, loaded by the meshing
child as "isolation_backends:NAME" (the child gets the tests' sys.path)."""
from __future__ import annotations

import ctypes
import mmap
import os
import time


def segfault(brep_path, manifest, options=None):
    if options is not None and options.progress:
        options.progress("about to crash", 0.5)
    ctypes.string_at(0)  # reads address 0: SIGSEGV, as a native library's bug would


def hang(brep_path, manifest, options=None):
    if options is not None and options.progress:
        options.progress("spinning", 0.5)
    while True:
        time.sleep(0.05)


def hog_memory(brep_path, manifest, options=None):
    blocks = []
    for _ in range(256):  # 64 GB of address space at most: a missing cap fails the test, not the machine
        blocks.append(mmap.mmap(-1, 256 * 1024 * 1024))  # address space, no RAM until touched
    raise RuntimeError(f"allocated {len(blocks) // 4} GB: no memory cap")


def noisy(brep_path, manifest, options=None):
    """Prints to fd 1 as OCCT and gmsh do, then refuses like a backend would."""
    os.write(1, b"Not a TShape table\n")
    print("garbage on stdout", flush=True)
    from mesher.backends import MeshingError

    raise MeshingError("noisy backend: nothing to mesh")


def hog_then_fail(brep_path, manifest, options=None):
    """Takes address space until the cap refuses more, then fails as gmsh does: a plain
    Exception with an empty message."""
    blocks = []
    try:
        for _ in range(256):
            blocks.append(mmap.mmap(-1, 256 * 1024 * 1024))
    except OSError:
        raise Exception("") from None
    raise RuntimeError("no memory cap")


def hog_then_crash(brep_path, manifest, options=None):
    """Takes address space until the cap refuses more, holds it a moment, then dies by a
    signal, as native code that cannot allocate may."""
    blocks = []
    try:
        for _ in range(256):
            blocks.append(mmap.mmap(-1, 256 * 1024 * 1024))
    except OSError:
        time.sleep(0.5)
        ctypes.string_at(0)
    raise RuntimeError("no memory cap")


def kernels_loaded(brep_path, manifest, options=None):
    """Refuses with the geometry kernels this meshing process has loaded, by module name."""
    import sys

    from mesher.backends import MeshingError

    loaded = sorted(name for name in ("OCP", "gmsh", "cadquery", "netgen") if name in sys.modules)
    raise MeshingError(f"kernels loaded: {', '.join(loaded) or 'none'}")
