"""The faces meshed in groups, each group in a process of its own (`mesh_in_groups`).

The curves are meshed once, in this process. Then every group of faces is meshed in a
child forked from this process: it makes a gmsh model of its faces alone, from a BREP
of them, with our curves' mesh, node for node and number for number
(`group_model.load_group_model`; where the BREP cannot be cut without OpenCASCADE, it
removes from the whole model it inherited every entity its faces do not need instead,
`_keep_only`, which costs what is removed times what is left), meshes them and sends back their
elements and interior nodes, its curve nodes mapped onto ours by their place along
the same curve (`read_group`). So the groups' meshes meet node for node.

What a child computes depends only on this process's state and on its group, never
on the other children, on how many run at once or on which finishes first; the
groups are a function of the manifest alone (`face_groups`) and are put together in
group order (`assemble`). So the mesh is the same, byte for byte, whatever ``jobs``
is. Each child also holds only its own group's 2D working memory (Packing of
Parallelograms needs about 1 MB per face), which bounds memory on large models.

A group whose meshing fails is meshed again in a fresh child with the fallback
options (`generate.generate_group_2d`); the note says which group.
"""
from __future__ import annotations

import math
import os
import signal
import struct
import sys
import time
from dataclasses import dataclass, field
from multiprocessing import Pipe
from multiprocessing.connection import wait

import numpy as np

from ...build import RawMesh, flip_against
from ...manifest import Manifest
from ...progress import Step, send
from ...resources import BusyBeside, die_with_parent, in_fresh_heap, malloc_arenas, reap_child
from ...timeline import clock, process_cpu
from ..base import MesherCrashError, MeshingError, MeshMemoryError
from .curve_table import CurveTable, node_rows
from .curve_table import read as read_curve_table
from .extract import faces_elements, normals_at
from .group_model import GroupModels, load_group_model, needed_entities
from .match import GmshEntities
from .session import one_line

MIN_FACES_PER_GROUP = 48
MAX_GROUPS = 64
"""Groups hold at least 48 faces (a child's start costs a few ms and scans the model
once), and there are at most 64 of them (so that large models get large groups rather
than many scans of the whole model)."""

MAX_OWN_MODEL_GROUP = 128
"""Where each group is meshed in a model of its own (`group_model`), it holds at most
this many faces. A child's own memory grows with its group's faces, about 1.4 MB each
with Packing of Parallelograms (15 x 15 grid: groups of 221 faces 361 MB USS, of 56
faces 123 MB), so the 30 x 30 grid's 64 groups of 856 faces took 1.28 GB each. An own
model's set-up costs in proportion to its faces, so more, smaller groups cost little
time there (the cut-down whole model of smaller models costs per group). Models of at
most 64 x 128 faces are grouped as before."""

STRUCTURED_GROUP_FACTOR = 16
"""How many times more faces a group of structured faces holds than one of other faces:
it costs a fork and a few ms of transfinite meshing (G1: 48-face groups 0.04-0.07 s
each, most of it the child's start), and a transfinite face needs no cross field. Its
grid follows from its curves' nodes alone, so the groups' size changes no byte of the
mesh (G1, G2, W1, double_bottom, the 15 x 15 and 30 x 30 grids). A fork costs this
process in proportion to its size, so the groups' forks grew with the model twice
over: the 30 x 30 grid's 100 groups of 512 structured faces (with 4 here) took 1.4 s
of this process's CPU in forks alone (11 ms each, 23 ms of wall time), its 25 groups
of 2,048 half that, with children of 133 MB USS instead of 41 and the same PSS peak."""

MOVE_LIMIT = 0.05
"""How far (a share of the element size) a child may put a curve node away from this
process's node at the same place along the same curve before the mesh is refused."""



def can_fork() -> bool:
    return hasattr(os, "fork") and sys.platform.startswith("linux")


def default_jobs() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def face_groups(manifest: Manifest, own_models: bool = False, structured: set[int] | None = None,
                apart: set[int] | frozenset = frozenset()) -> list[list[int]]:
    """Manifest face indices in consecutive runs of about equal size (manifest order);
    with `own_models` (each group meshed in a model of its own) of at most
    `MAX_OWN_MODEL_GROUP` faces. The `structured` faces (transfinite) are grouped
    among themselves, after the others, in groups `STRUCTURED_GROUP_FACTOR` times as
    large: a group of structured faces alone is meshed without Packing of
    Parallelograms' background mesh (`generate.generate_group_2d`), and PP does not
    remesh them with its patterns, which lose quality on them (G1 xi 91.6 -> 92.4,
    G2 91.5 -> 93.1, double_bottom 83.6 -> 88.9, with the same elements counted). The
    faces `apart` (meshed elsewhere, `direct`) are in no group; the groups' size is the
    same without them, so that the other faces are grouped as they would be with them."""
    indices = [f.index for f in manifest.faces if f.index not in apart]
    if not indices:
        return []
    per_group = max(MIN_FACES_PER_GROUP, math.ceil(len(manifest.faces) / MAX_GROUPS))
    if own_models:
        per_group = max(MIN_FACES_PER_GROUP, min(per_group, MAX_OWN_MODEL_GROUP))
    structured = structured or set()
    kinds = [([f for f in indices if f not in structured], per_group),
             ([f for f in indices if f in structured], per_group * STRUCTURED_GROUP_FACTOR)]
    return [run for kind, size in kinds if kind for run in _runs(kind, size)]


def _runs(indices: list[int], per_group: int) -> list[list[int]]:
    n_groups = math.ceil(len(indices) / per_group)
    size = math.ceil(len(indices) / n_groups)
    return [indices[s : s + size] for s in range(0, len(indices), size)]


@dataclass
class GroupMesh:
    """What one child sends back: the shell elements of its faces (a curve node as our
    number for it, a node inside a face as -(1 + its row in `coords`)) and where the
    nodes inside the faces are. The elements are in flat arrays, face after face: a few
    arrays to pickle and unpickle, where three per face cost the meshing process 0.45 s
    of the 30 x 30 grid's 2D step (its children 0.7 s more)."""

    face_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """The group's faces (manifest indices), in the order their elements follow."""
    quads: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), dtype=np.int64))
    quad_counts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """How many of `quads` each face of `face_index` has."""
    trias: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    tria_counts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    coords: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    boundary_moved: int = 0
    """Curve nodes the child put elsewhere than this process (Packing of Parallelograms
    meshes the curves again after its background mesh; the same nodes, a few slightly
    moved: G1 1 node by 0.29 mm, W1 44 nodes by up to 1.2 mm, with 115 mm elements)."""
    boundary_move_max: float = 0.0
    sicn: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """gmsh's minSICN of every element, face after face."""
    errors: list[str] = field(default_factory=list)
    """gmsh's error messages while meshing the group."""
    relocated: int = 0
    """Faces whose inner nodes were moved towards square corners (`mesher.relocate`)."""
    relocate_seconds: float = 0.0
    seconds: float = 0.0
    setup_seconds: float = 0.0
    """The part of `seconds` spent making the group's model (before meshing it)."""
    peak_rss_mb: float = 0.0
    """The child's peak RSS, which counts the pages it shares with this process."""
    uss_mb: float = 0.0
    pss_mb: float = 0.0
    """The child's own memory once its faces are meshed: unique (USS) and proportional
    (PSS: its own plus its share of those it shares, `/proc/<pid>/smaps_rollup`)."""
    started: float = 0.0
    ended: float = 0.0
    """When the child began and ended its work (`mesher.timeline.clock`)."""
    cpu: float = 0.0
    """The CPU time the child spent (user + system)."""


@dataclass
class GroupRun:
    meshes: list[GroupMesh]
    notes: list[str]
    stats: dict


def group_costs(manifest: Manifest, groups: list[list[int]], algorithm: dict[int, str],
                face_sizes: dict[int, float], size: float) -> list[float]:
    """An estimate of each group's meshing time, to start the longest first: the elements
    of its faces (area / size squared), a structured face's at a tenth (a grid costs
    next to nothing), and a fixed cost per group (the child's start, PP's background mesh)."""
    area = {f.index: f.area for f in manifest.faces}
    costs = []
    for group in groups:
        elements = 0.0
        for f in group:
            n = area[f] / max(face_sizes.get(f, size), 1e-9) ** 2
            elements += 0.1 * n if algorithm.get(f) == "structured" else n
        costs.append(GROUP_BASE_COST + elements)
    return costs


GROUP_BASE_COST = 200.0
"""A group's fixed cost in the unit of `group_costs` (elements): measured on G1, a group of
48 structured faces took as long as about 200 elements of free faces."""


def mesh_in_groups(manifest: Manifest, ents: GmshEntities, groups: list[list[int]], jobs: int,
                   mesh_group, size: float, progress=None, costs: list[float] | None = None,
                   models: GroupModels | None = None, nodes: "CurveNodes | None" = None,
                   finish=None, curve_ends: dict[int, tuple[int, ...]] | None = None,
                   beside: BusyBeside | None = None, meanwhile=None, faces_meanwhile: int = 0) -> GroupRun:
    """Mesh every group in a forked child, at most `jobs` at a time, the costliest first
    (`costs`, an estimate per group: `group_costs`; default: in group order). `mesh_group(tags,
    fallback)` runs in the child once its model holds the group's faces alone (its own
    model made from `models`, or, without, the whole model cut down); it
    meshes them and returns the fallback note or None. A curve node a child puts more than
    MOVE_LIMIT x `size` away from ours refuses the mesh. Returns the groups' meshes in
    group order: what a child makes depends on its group alone, so neither the order the
    groups start in nor `jobs` changes the mesh. `nodes`: this process's curve nodes
    (`curve_nodes`), where it has read them already (before dropping the whole model).
    `finish(tags)`, if given, runs in the child after `mesh_group` and returns how many of
    the faces it relocated (`relocate.relocate_in_model`). `curve_ends`: curve tag -> its
    vertices' tags (`group_model.curve_ends_of`), so that a child reads its curves' mesh
    without asking gmsh for their boundaries. `beside`: a process working on the same
    cores meanwhile; while it lives one child fewer meshes at once (`BusyBeside`).
    `meanwhile()`: work of this process's own once the first children have started (the
    faces meshed here, `direct`), `faces_meanwhile` faces, which the progress counts
    with the groups'."""
    jobs = max(1, int(jobs))
    beside = beside or BusyBeside(None)
    at_once_max = 0
    nodes = nodes if nodes is not None else curve_nodes()
    move_limit = MOVE_LIMIT * size
    results: list[GroupMesh | None] = [None] * len(groups)
    notes: list[str] = []
    order = sorted(range(len(groups)), key=lambda g: (-costs[g], g)) if costs is not None else range(len(groups))
    pending = [(g, False) for g in order]
    running: dict = {}  # reader -> (group, fallback, pid)
    exiting: list[int] = []  # children whose result is read, not yet reaped
    t0 = time.perf_counter()
    done = 0
    faces_done, n_faces = 0, sum(len(g) for g in groups) + faces_meanwhile

    def tell() -> None:
        send(progress, Step("mesh 2D", done=faces_done, total=n_faces, unit="faces",
                            detail=f"{done}/{len(groups)} groups", fraction=0.4 + 0.5 * done / max(1, len(groups))))

    def work(g: int, fallback: bool):
        return _child(ents, groups[g], fallback, mesh_group, nodes, move_limit, models, finish, curve_ends)

    arenas = malloc_arenas()  # once: counting them walks the free chunks (30 x 30 grid: 25 ms a child)

    spare: list[Spare] = []  # a child forked ahead, waiting to be told its group

    def start_children() -> None:
        nonlocal at_once_max
        while pending and len(running) < beside.cores_left(jobs):
            g, fallback = pending.pop(0)
            child = spare.pop() if spare else _start_spare(work, arenas)
            child.start(g, fallback)
            running[child.reader] = (g, fallback, child.pid)
        at_once_max = max(at_once_max, len(running))
        if pending and not spare:  # the next one's fork while these work, not when a slot is free
            spare.append(_start_spare(work, arenas))

    tell()
    finished: list = []  # (reader, (group, fallback, pid)) of children that have done their work
    try:
        if meanwhile is not None:
            start_children()
            meanwhile()
            faces_done += faces_meanwhile
            if not groups:
                tell()
        while pending or running:
            start_children()
            # a child that has something to say has done its work: the next ones start before
            # its result is read, and it is reaped once it has exited, not waited for (its
            # memory takes a while to free)
            finished = [(reader, running.pop(reader)) for reader in wait(*_waited_on(running, pending, beside, jobs))
                        if reader in running]
            start_children()
            while finished:
                reader, (g, fallback, pid) = finished.pop(0)
                exiting.append(pid)
                status, payload = _receive(reader, pid, f"face group {g + 1}", reap=False)
                if status == "failed" and not fallback:
                    pending.insert(0, (g, True))
                    continue
                if status == "failed":
                    raise MeshingError(f"2D meshing of face group {g + 1} failed: {payload}")
                note, mesh = payload
                if note:
                    notes.append(f"face group {g + 1} (faces {groups[g][0]}-{groups[g][-1]}): {note}")
                results[g] = mesh
                done += 1
                faces_done += len(groups[g])
                tell()
            exiting[:] = [pid for pid in exiting if not _reaped(pid)]
    finally:
        beside.close()
        for child in spare:
            child.dismiss()
            exiting.append(child.pid)
        for reader, (_, _, pid) in list(running.items()) + finished:
            _kill(pid)
            reader.close()
        for pid in exiting:
            reap_child(pid)
    stats = {
        "face_groups": len(groups),
        "jobs": jobs,
        "groups_at_once_max": at_once_max,
        "time_2d_groups": time.perf_counter() - t0,
        "group_model": "own" if models is not None else "cut",
        "group_seconds_max": max((m.seconds for m in results), default=0.0),
        "group_setup_seconds_max": max((m.setup_seconds for m in results), default=0.0),
        "group_peak_rss_mb_max": max((m.peak_rss_mb for m in results), default=0.0),
        "group_uss_mb_max": max((m.uss_mb for m in results), default=0.0),
        "group_pss_mb_max": max((m.pss_mb for m in results), default=0.0),
        "curve_nodes_moved_in_groups": sum(m.boundary_moved for m in results),
        "faces_relocated": sum(m.relocated for m in results),
        "time_relocate_cpu": sum(m.relocate_seconds for m in results),
        "curve_node_move_max_mm": max((m.boundary_move_max for m in results), default=0.0),
    }
    return GroupRun(meshes=list(results), notes=notes, stats=stats)


BESIDE_POLL_SECONDS = 0.1
"""How often a busy process beside is looked at where its end cannot be waited on."""


def _waited_on(running: dict, pending: list, beside: BusyBeside, jobs: int) -> tuple[list, float | None]:
    """What the scheduler waits on, and for how long: the running children's readers and,
    while a process beside holds a core that a pending group could use, its end. Not at
    all where a pending group has a core now: the process beside may have ended since
    the children were started (waiting on the children alone, the next group waited for
    the first to end: 2.2 s in CI run 80)."""
    if pending and len(running) < beside.cores_left(jobs):
        return list(running), 0.0
    if not pending or beside.cores_left(jobs) == jobs:
        return list(running), None
    ended = beside.end_signal()
    if ended is None:
        return list(running), BESIDE_POLL_SECONDS
    return list(running) + [ended], None


def in_child(work, what: str):
    """`work()` run in a child forked from this process, and what it returned (it must
    pickle). The meshing itself always runs in a child: a process that has meshed faces
    keeps OpenMP worker threads, and a child forked from it would wait for them forever."""
    reader, pid = _start_child(lambda: ("ok", work()))
    return _receive(reader, pid, what)[1]


def _start_child(work, arenas: int | None = None):
    """Fork a child that sends `work()` (a (status, payload) pair) through a pipe and exits,
    working in a fresh heap (`in_fresh_heap`; `arenas`: this process's malloc arenas, if
    known)."""
    reader, writer = Pipe(duplex=False)
    pid = os.fork()
    if pid == 0:  # the child: never returns
        code = 0
        try:
            reader.close()
            die_with_parent()
            in_fresh_heap(lambda: writer.send(work()), arenas)
        except BaseException as exc:  # noqa: BLE001 - everything goes to the parent
            try:
                writer.send(("error", f"{type(exc).__name__}: {one_line(exc)}"))
            except BaseException:  # noqa: BLE001
                code = 1
        finally:
            os._exit(code)
    writer.close()
    return reader, pid


@dataclass
class Spare:
    """A child forked ahead of its group (`_start_spare`): it waits for `start(g,
    fallback)`, then sends `work(g, fallback)` through `reader` and exits. What it does
    depends only on the state it was forked with, which the face groups' step does not
    change (the groups' inputs), so forking it early changes nothing it makes; it takes
    the fork, which costs in proportion to this process's size (30 x 30 grid: about 60 ms
    on a loaded machine), off the time a free core waits for its next group."""

    reader: object
    pid: int
    orders: int
    """The pipe's end its group is written to."""

    def start(self, g: int, fallback: bool) -> None:
        os.write(self.orders, struct.pack(_ORDER, g, int(fallback)))
        os.close(self.orders)

    def dismiss(self) -> None:
        """Let it go without a group (it exits at once)."""
        try:
            os.close(self.orders)
        except OSError:
            pass
        self.reader.close()


_ORDER = "<qq"
"""A spare's group and whether it is a fallback, as written to it."""


def _start_spare(work, arenas: int | None = None) -> Spare:
    """Fork a child that waits for its group (`Spare.start`), then sends `work(g,
    fallback)` (a (status, payload) pair) through a pipe and exits; it exits at once
    where its orders' pipe is closed without one."""
    orders_in, orders = os.pipe()

    def when_told():
        os.close(orders)
        told = os.read(orders_in, struct.calcsize(_ORDER))
        if len(told) != struct.calcsize(_ORDER):
            os._exit(0)  # dismissed
        g, fallback = struct.unpack(_ORDER, told)
        return work(g, bool(fallback))

    reader, pid = _start_child(when_told, arenas)
    os.close(orders_in)
    return Spare(reader, pid, orders)


def curve_nodes(table: CurveTable | None = None) -> "CurveNodes":
    """This process's curve and vertex nodes (after the curves are meshed): per curve its
    node numbers in order along it, per vertex its node; the children map theirs onto
    these. From `table` (`curve_table.read`, the current model's) where given."""
    import gmsh

    table = table if table is not None else read_curve_table()
    curves = [c for _, c in gmsh.model.getEntities(1)]
    rows = node_rows(table, [(1, c) for c in curves])
    if rows is None:
        raise MeshingError("the curves' nodes and their parameters do not pair up")
    ordered = table.node_tags[rows[0]].astype(np.int64)
    along = dict(zip(curves, np.split(ordered, np.cumsum(rows[1])[:-1]))) if curves else {}
    at_vertex = {}
    for _, v in gmsh.model.getEntities(0):
        tags, _, _ = table.entity_nodes(0, v)
        if len(tags):
            at_vertex[v] = int(tags[0])
    tags, xyz, _ = gmsh.model.mesh.getNodes()
    return CurveNodes(along, at_vertex, np.asarray(tags, dtype=np.int64), np.asarray(xyz, dtype=float).reshape(-1, 3))


@dataclass
class CurveNodes:
    along: dict[int, np.ndarray]
    at_vertex: dict[int, int]
    tags: np.ndarray
    coords: np.ndarray
    order: np.ndarray = field(default=None)
    """`tags` sorted (argsort), made once here rather than in every child (0.06 s each
    for the 30 x 30 grid's 700,000 curve nodes)."""
    span: float = field(default=None)
    """The largest side of the nodes' bounding box, at least 1 (the scale of a node's
    move), made once here too: each child took 30 ms for it on the 30 x 30 grid."""

    def __post_init__(self):
        if self.order is None:
            self.order = np.argsort(self.tags, kind="stable")
        self._sorted = self.tags[self.order]
        if self.span is None:
            self.span = max(1.0, float(np.ptp(self.coords, axis=0).max())) if len(self.coords) else 1.0

    def rows_of(self, tags: np.ndarray) -> np.ndarray:
        """The rows of `tags` (each one of ours) in `self.tags` / `self.coords`."""
        return self.order[np.searchsorted(self._sorted, tags)]


def _keep_only(tags: list[int]) -> tuple[set[int], set[int]]:
    """Remove from the child's model every entity the group's faces do not need (so that
    what gmsh does per model, e.g. Packing of Parallelograms meshing the curves again
    after its background mesh, is done for the group only); returns the curves and
    vertices kept."""
    import gmsh

    keep1, keep0 = needed_entities(tags)
    keep2 = set(tags)
    gmsh.model.removeEntities([(2, t) for _, t in gmsh.model.getEntities(2) if t not in keep2])
    gmsh.model.removeEntities([(1, t) for _, t in gmsh.model.getEntities(1) if t not in keep1])
    gmsh.model.removeEntities([(0, t) for _, t in gmsh.model.getEntities(0) if t not in keep0])
    return keep1, keep0


def _child(ents: GmshEntities, group: list[int], fallback: bool, mesh_group, nodes: CurveNodes,
           move_limit: float, models: GroupModels | None, finish=None, curve_ends: dict | None = None):
    import gmsh

    started = clock()
    t0 = time.perf_counter()
    tags = [ents.face_tag[f] for f in group]
    gmsh.logger.stop()
    gmsh.logger.start()
    if models is not None:
        curves, vertices = load_group_model(models, tags)
    else:
        curves, vertices = _keep_only(tags)
    setup_seconds = time.perf_counter() - t0
    try:
        note = mesh_group(tags, fallback)
    except Exception as exc:  # gmsh raises plain Exception
        return ("failed", one_line(exc))
    t_finish = time.perf_counter()
    relocated = finish(tags) if finish is not None else 0
    t_finish = time.perf_counter() - t_finish
    if models is not None and models.whole is not None:
        curve_ends = models.whole.curve_ends
    mesh = read_group(group, ents, curves, vertices, nodes, move_limit, curve_ends)
    mesh.relocated, mesh.relocate_seconds = relocated, t_finish
    mesh.errors = [one_line(m) for m in gmsh.logger.get() if m.startswith("Error")][:5]
    mesh.seconds = time.perf_counter() - t0
    mesh.setup_seconds = setup_seconds
    mesh.peak_rss_mb = _peak_rss_mb()
    mesh.uss_mb, mesh.pss_mb = own_memory_mb()
    mesh.started, mesh.ended, mesh.cpu = started, clock(), process_cpu()  # a forked child's CPU starts at 0
    return ("ok", (note, mesh))


def read_group(group: list[int], ents: GmshEntities, curves: set[int], vertices: set[int], nodes: CurveNodes,
               move_limit: float, curve_ends: dict[int, tuple[int, ...]] | None = None) -> GroupMesh:
    """The shell elements of the group's faces (in the child): a node on a curve or
    vertex as this process's number for it (the same place along the same curve), a node
    inside a face as -(1 + its row in `coords`). The curves' nodes are read in bulk
    (`curve_table.read`, with `curve_ends` where known)."""
    import gmsh

    out = GroupMesh()
    child, parent = [], []
    table = read_curve_table(curve_ends)
    along = sorted(curves)
    rows = node_rows(table, [(1, c) for c in along])
    if rows is None:
        raise MeshingError("the group's curve nodes and their parameters do not pair up")
    theirs = [nodes.along.get(c, np.zeros(0, dtype=np.int64)) for c in along]
    wrong = np.flatnonzero(rows[1] != np.array([len(t) for t in theirs], dtype=np.int64))
    if len(wrong):
        c = along[int(wrong[0])]
        raise MeshingError(f"curve {c} got {int(rows[1][wrong[0]])} inner nodes while its faces were meshed, "
                           f"{len(theirs[int(wrong[0])])} in the curves' mesh")
    if along:
        child.append(table.node_tags[rows[0]].astype(np.int64))
        parent.append(np.concatenate(theirs).astype(np.int64))
    for v in sorted(vertices):
        tags, _, _ = table.entity_nodes(0, v)
        if len(tags) and v in nodes.at_vertex:
            child.append(np.asarray(tags[:1], dtype=np.int64))
            parent.append(np.array([nodes.at_vertex[v]], dtype=np.int64))
    child_b = np.concatenate(child) if child else np.zeros(0, dtype=np.int64)
    parent_b = np.concatenate(parent) if parent else np.zeros(0, dtype=np.int64)
    interior, interior_xyz = [], []
    quads, trias, out.sicn = faces_elements(group, [ents.face_tag[f] for f in group])
    for f in group:
        ntags, xyz, _ = gmsh.model.mesh.getNodes(2, ents.face_tag[f], includeBoundary=False,
                                                 returnParametricCoord=False)
        interior.append(np.asarray(ntags, dtype=np.int64))
        interior_xyz.append(np.asarray(xyz, dtype=float).reshape(-1, 3))
    inner = np.concatenate(interior) if interior else np.zeros(0, dtype=np.int64)
    out.coords = np.concatenate(interior_xyz) if interior_xyz else np.zeros((0, 3))
    # child numbers -> ours: interior -(1 + i), boundary -> this process's number
    keys = np.concatenate([inner, child_b])
    values = np.concatenate([-(1 + np.arange(len(inner), dtype=np.int64)), parent_b])
    order = np.argsort(keys, kind="stable")
    keys, values = keys[order], values[order]

    def ours(conn: np.ndarray) -> np.ndarray:
        k = np.searchsorted(keys, conn)
        if len(keys) == 0 or np.any(k >= len(keys)) or np.any(keys[np.minimum(k, len(keys) - 1)] != conn):
            raise MeshingError("an element of the group uses a node on no face, curve or vertex of it")
        return values[k]

    out.face_index = np.asarray(group, dtype=np.int64)
    if group:
        out.quads, out.trias = ours(np.concatenate(quads)), ours(np.concatenate(trias))
        out.quad_counts = np.array([len(q) for q in quads], dtype=np.int64)
        out.tria_counts = np.array([len(t) for t in trias], dtype=np.int64)
    _orient(out, ents, nodes)
    if len(child_b):  # where the child put the boundary nodes, against ours
        all_tags, all_xyz, _ = gmsh.model.mesh.getNodes()
        all_tags = np.asarray(all_tags, dtype=np.int64)
        pos = np.argsort(all_tags)
        mine_xyz = np.asarray(all_xyz, dtype=float).reshape(-1, 3)[pos[np.searchsorted(all_tags[pos], child_b)]]
        theirs_xyz = nodes.coords[nodes.rows_of(parent_b)]
        moved = np.linalg.norm(mine_xyz - theirs_xyz, axis=1)
        if moved.max() > move_limit:
            i = int(np.argmax(moved))
            raise MeshingError(f"gmsh moved curve node {int(parent_b[i])} by {moved[i]:.3g} mm while meshing "
                               f"the group's faces (more than {move_limit:.3g} mm)")
        out.boundary_moved = int(np.count_nonzero(moved > 1e-9 * nodes.span))
        out.boundary_move_max = float(moved.max())
    return out


def _orient(out: GroupMesh, ents: GmshEntities, nodes: "CurveNodes") -> None:
    """Each element of the group turned (in place) counter-clockwise about its face's
    normal, as `build.orient` does, here where the face is in the model: the meshing
    process may have dropped the whole model. The centroids are taken from the nodes
    the mesh will have (this process's curve nodes, the child's nodes inside faces), so
    the elements turned are the ones `build.orient` would turn. The arithmetic is done
    for all the group's quads (and triangles) at once, row by row as for one face; gmsh
    is asked for each face's normals at its elements' centroids (once for a plane:
    `extract.normals_at`)."""
    def xyz(conn: np.ndarray) -> np.ndarray:
        flat = conn.ravel()
        inner = flat < 0
        p = np.empty((len(flat), 3))
        p[inner] = out.coords[-flat[inner] - 1]
        p[~inner] = nodes.coords[nodes.rows_of(flat[~inner])]
        return p.reshape(conn.shape + (3,))

    faces = out.face_index.tolist()
    for conn, counts in ((out.quads, out.quad_counts), (out.trias, out.tria_counts)):
        if not len(conn):
            continue
        points = xyz(conn)
        centroids = points.mean(axis=1)
        ref = np.empty((len(conn), 3))
        start = 0
        for f, n in zip(faces, counts.tolist()):
            if n:
                ref[start:start + n] = normals_at(ents.face_tag[f], centroids[start:start + n])
                start += n
        flip_against(points, conn, ref)


def _receive(reader, pid: int, what: str, reap: bool = True):
    """A child's (status, payload), or the error it sent or died of. With `reap`, the
    child is waited for; without, only where it sent nothing (to learn why)."""
    try:
        message = reader.recv()
    except (EOFError, OSError):
        message = None
    finally:
        reader.close()
    if reap or message is None:
        _, status = os.waitpid(pid, 0)
    if message is None:
        if os.WIFSIGNALED(status):
            sig = os.WTERMSIG(status)
            name = signal.Signals(sig).name if sig in signal.Signals.__members__.values() else str(sig)
            if sig == signal.SIGKILL:
                raise MeshMemoryError(f"the meshing of {what} was killed (SIGKILL; out of memory?)")
            raise MesherCrashError(f"the meshing of {what} crashed ({name})")
        raise MesherCrashError(f"the meshing of {what} ended without a result "
                               f"(exit {os.WEXITSTATUS(status)})")
    kind, payload = message
    if kind == "error":
        if "MemoryError" in payload or "bad_alloc" in payload:
            raise MeshMemoryError(f"the meshing of {what} ran out of memory: {payload}")
        raise MeshingError(f"the meshing of {what} failed: {payload}")
    return kind, payload


def assemble(group_meshes: list[GroupMesh], curve_tags: np.ndarray, curve_coords: np.ndarray,
             raw: RawMesh, sicn: list[np.ndarray]) -> list[str]:
    """The groups' elements and nodes added to `raw` (which holds the curves' and
    points' mesh from this process): the nodes inside the faces numbered after the curve
    nodes, face by face in face order (`inner_node_ids`), whichever group meshed a face;
    every element checked to use only curve nodes of this process and its own group's.
    Returns gmsh's error messages."""
    known = np.sort(curve_tags)
    next_id = (int(known[-1]) if len(known) else 0) + 1
    ids, xyz = [curve_tags], [curve_coords]
    by_face: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    errors: list[str] = []
    numbers = inner_node_ids(group_meshes, next_id)
    for g, mesh in enumerate(group_meshes):
        new_ids = numbers[g]
        ids.append(new_ids)
        xyz.append(mesh.coords)

        def ours(conn: np.ndarray, g=g, new_ids=new_ids) -> np.ndarray:
            conn = np.asarray(conn, dtype=np.int64)
            out = conn.copy()
            inner = conn < 0
            if np.any(inner):
                local = -conn[inner] - 1
                if np.any(local >= len(new_ids)):
                    raise MeshingError(f"face group {g + 1}: an element uses a node the group did not send")
                out[inner] = new_ids[local]
            on_curves = conn[~inner]
            if len(on_curves):
                k = np.searchsorted(known, on_curves)
                if np.any(k >= len(known)) or np.any(known[np.minimum(k, len(known) - 1)] != on_curves):
                    raise MeshingError(f"face group {g + 1}: an element uses a node of no curve")
            return out

        faces = mesh.face_index.tolist()
        for kind, conn, counts in ((1, mesh.quads, mesh.quad_counts), (2, mesh.trias, mesh.tria_counts)):
            if not faces:
                break
            parts = np.split(ours(conn), np.cumsum(counts)[:-1])  # all the group's at once, then per face
            for face, mine in zip(faces, parts):
                by_face[face] = (mine,) if kind == 1 else (by_face[face][0], mine)
        if len(mesh.sicn):
            sicn.append(mesh.sicn)
        errors.extend(mesh.errors)
    for face in sorted(by_face):
        quads, trias = by_face[face]
        if len(quads):
            raw.quads.append((face, quads))
        if len(trias):
            raw.trias.append((face, trias))
    raw.node_ids = np.concatenate(ids)
    raw.coords = np.concatenate(xyz)
    return errors


def inner_node_ids(group_meshes: list[GroupMesh], first: int) -> list[np.ndarray]:
    """Per group, the numbers (from `first` up) of the nodes inside its faces: face by
    face in face order, each face's in the order its group listed them (a node no element
    uses, last). So the numbers do not depend on how the faces were grouped, nor on which
    were meshed in the meshing process (`direct`) and which in groups."""
    unused = np.iinfo(np.int64).max
    owners = []
    for mesh in group_meshes:
        owner = np.full(len(mesh.coords), unused, dtype=np.int64)
        for conn, counts in ((mesh.quads, mesh.quad_counts), (mesh.trias, mesh.tria_counts)):
            conn = np.asarray(conn, dtype=np.int64)
            if not conn.size:
                continue
            face_of = np.broadcast_to(np.repeat(mesh.face_index, counts)[:, None], conn.shape)
            inner = conn < 0
            rows = -conn[inner] - 1
            known = rows < len(owner)  # the others are refused where the elements are numbered
            owner[rows[known]] = face_of[inner][known]  # a face's inner nodes are its own
        owners.append(owner)
    if not owners:
        return []
    owner = np.concatenate(owners)
    group = np.concatenate([np.full(len(o), g, dtype=np.int64) for g, o in enumerate(owners)])
    row = np.concatenate([np.arange(len(o), dtype=np.int64) for o in owners])
    rank = np.empty(len(owner), dtype=np.int64)
    rank[np.lexsort((row, group, owner))] = np.arange(len(owner), dtype=np.int64)
    return np.split(first + rank, np.cumsum([len(o) for o in owners])[:-1])


def _reaped(pid: int) -> bool:
    """Whether a child that has sent its result has exited (and is reaped now)."""
    try:
        return os.waitpid(pid, os.WNOHANG)[0] != 0
    except ChildProcessError:
        return True



def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass


def own_memory_mb(pid="self") -> tuple[float, float]:
    """A process's unique and proportional set sizes (USS, PSS) in MB (Linux; 0 elsewhere)."""
    fields = {}
    try:
        with open(f"/proc/{pid}/smaps_rollup", "rb") as rollup:
            for line in rollup:
                name, _, rest = line.partition(b":")
                if name in (b"Pss", b"Private_Clean", b"Private_Dirty"):
                    fields[name] = int(rest.split()[0]) / 1024.0
    except (OSError, ValueError, IndexError):
        return 0.0, 0.0
    return fields.get(b"Private_Clean", 0.0) + fields.get(b"Private_Dirty", 0.0), fields.get(b"Pss", 0.0)


def _peak_rss_mb() -> float:
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    except ImportError:  # pragma: no cover - not POSIX
        return 0.0
