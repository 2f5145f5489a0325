"""What a forked child's allocations cost where the parent's heap is large and scattered
with freed chunks, in the child's own thread (`mesher.resources.in_fresh_heap`, which
the face groups' children mesh in) and in the thread that forked it.

    python bench/fresh_heap.py [--parent-mb 600] [--child-mb 40] [--repeat 5]

The parent allocates --parent-mb in 1 KB blocks and frees every other one (what a
meshing process holds once it has dropped its whole model); each child then allocates
--child-mb in blocks of mixed sizes and frees them, as a group's set-up does. Printed:
the child's page faults and CPU time, medians over --repeat children of each kind.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import pickle
import resource
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mesher.resources import in_fresh_heap  # noqa: E402

LIBC = ctypes.CDLL(None)
LIBC.malloc.restype = ctypes.c_void_p
LIBC.malloc.argtypes = [ctypes.c_size_t]
LIBC.free.argtypes = [ctypes.c_void_p]
LIBC.memset.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t]


def scattered_heap(megabytes: int) -> list[int]:
    """`megabytes` of 1 KB blocks, every other one freed again; the kept ones returned."""
    blocks = [LIBC.malloc(1024) for _ in range(megabytes * 1024)]
    for block in blocks:
        LIBC.memset(block, 1, 1024)
    for block in blocks[::2]:
        LIBC.free(block)
    return blocks[1::2]


def child_work(megabytes: int) -> tuple[int, float]:
    """Allocate and write `megabytes` in blocks of 64 B to 4 KB, then free them: the page
    faults and CPU seconds it took."""
    start = resource.getrusage(resource.RUSAGE_SELF)
    sizes = [64 << (k % 7) for k in range(megabytes * 1024 * 1024 // 1000)]
    blocks = []
    for size in sizes:
        block = LIBC.malloc(size)
        LIBC.memset(block, 2, size)
        blocks.append(block)
    for block in blocks:
        LIBC.free(block)
    end = resource.getrusage(resource.RUSAGE_SELF)
    return end.ru_minflt - start.ru_minflt, (end.ru_utime + end.ru_stime) - (start.ru_utime + start.ru_stime)


def in_a_child(work) -> tuple[int, float]:
    reader, writer = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            os.close(reader)
            with os.fdopen(writer, "wb") as out:
                pickle.dump(work(), out)
        finally:
            os._exit(0)
    os.close(writer)
    with os.fdopen(reader, "rb") as source:
        answer = pickle.load(source)
    os.waitpid(pid, 0)
    return answer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parent-mb", type=int, default=600)
    parser.add_argument("--child-mb", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    t = time.perf_counter()
    kept = scattered_heap(args.parent_mb)
    print(f"parent: {args.parent_mb} MB in 1 KB blocks, every other one freed ({time.perf_counter() - t:.1f} s)")
    kinds = {"the forking thread": lambda: child_work(args.child_mb),
             "a thread of its own": lambda: in_fresh_heap(lambda: child_work(args.child_mb))}
    runs: dict[str, list[tuple[int, float]]] = {name: [] for name in kinds}
    for _ in range(args.repeat):  # alternated: the machine's load falls on both alike
        for name, work in kinds.items():
            runs[name].append(in_a_child(work))
    print(f"\n{'child allocates in':22s} {'page faults':>12s} {'CPU s':>8s}")
    for name, results in runs.items():
        faults = statistics.median(r[0] for r in results)
        cpu = statistics.median(r[1] for r in results)
        print(f"{name:22s} {faults:12,.0f} {cpu:8.3f}")
    del kept


if __name__ == "__main__":
    main()
