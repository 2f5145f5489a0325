"""One face group fewer at once while another process works on the same cores (issue 10):
`shipcad run`'s repair child writes the STEP while the mesher meshes, and two groups
beside it made three CPU-bound processes on two cores, whose CPU grew by a third. The
mesh does not depend on how many groups run at once."""
from __future__ import annotations

import os
import pickle
import subprocess
import sys
import time
from multiprocessing.connection import wait

import pytest

from mesher.isolated import start_worker
from mesher.resources import BusyBeside
from mesher.run import mesh_folder
from mesher.timeline import clock

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="a process's start time is read in /proc")


def _sleeper() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])


def test_a_living_process_takes_one_core_while_it_lives():
    sleeper = _sleeper()
    try:
        beside = BusyBeside(sleeper.pid)
        assert beside.alive()
        assert [beside.cores_left(jobs) for jobs in (1, 2, 4)] == [1, 1, 3]
        sleeper.kill()
        os.waitid(os.P_PID, sleeper.pid, os.WEXITED | os.WNOWAIT)  # ended, not reaped: a zombie
        assert not beside.alive() and beside.cores_left(2) == 2
    finally:
        sleeper.kill()
        sleeper.wait()
    assert not beside.alive()
    assert BusyBeside(None).cores_left(2) == 2 and not BusyBeside(None).alive()


def test_a_pid_given_again_is_not_the_process_it_was():
    beside = BusyBeside(os.getpid())
    assert beside.alive()
    beside.started -= 1  # as if this pid had been another process's when it was given
    assert not beside.alive() and beside.cores_left(2) == 2


def test_groups_mesh_one_at_a_time_beside_a_busy_process_and_give_the_same_mesh(repaired):
    folder = repaired("double_bottom")
    in_groups = {"transfinite_here": 0}  # the structured faces on planes in groups too, not meshed in the worker
    free = mesh_folder(folder, jobs=2, extra=in_groups)
    assert free.stats["face_groups"] >= 2 and free.stats["groups_at_once_max"] == 2
    sleeper = _sleeper()
    try:
        worker = start_worker("gmsh-pp")
        worker.busy_beside = BusyBeside(sleeper.pid)
        busy = mesh_folder(folder, jobs=2, worker=worker, extra=in_groups)
    finally:
        sleeper.kill()
        sleeper.wait()
    assert busy.stats["groups_at_once_max"] == 1
    for name in ("nodes", "quads", "trias", "beams", "quad_group", "tria_group", "beam_group", "quad_face"):
        x, y = getattr(free.mesh, name), getattr(busy.mesh, name)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name


@pytest.mark.skipif(not hasattr(os, "pidfd_open"), reason="no pidfd on this system")
def test_a_pidfd_says_when_the_process_ends():
    sleeper = _sleeper()
    beside = BusyBeside(sleeper.pid)
    try:
        signal = beside.end_signal()
        assert signal is not None and beside.end_signal() == signal  # opened once
        assert wait([signal], timeout=0.2) == []
        sleeper.kill()
        assert wait([signal], timeout=10) == [signal]
        sleeper.wait()
        assert not beside.alive()
    finally:
        sleeper.kill()
        sleeper.wait()
        beside.close()
    assert BusyBeside(sleeper.pid).end_signal() is None  # gone: nothing to wait on
    this_one = BusyBeside(os.getpid())
    assert this_one.end_signal() is not None
    copy = pickle.loads(pickle.dumps(this_one))  # as the meshing process gets it: opens its own
    assert copy._end_signal is None and copy.alive() and copy.end_signal() not in (None, this_one.end_signal())
    this_one.close()
    copy.close()


@pytest.mark.parametrize("pidfd", [True, False], ids=["pidfd", "polled"])
def test_a_group_starts_as_soon_as_the_process_beside_ends(repaired, tmp_path, monkeypatch, pidfd):
    """The first group's child waits 2 s before it meshes; the process beside ends 0.2 s
    after that child has started. The second group starts then, not once the first is
    done (as when the scheduler woke only for its children: G1 waited 0.55 s so); without
    pidfds, the scheduler looks at the process every `BESIDE_POLL_SECONDS`."""
    import importlib

    from mesher.engines.gmsh import groups

    run = importlib.import_module("mesher.engines.gmsh.run")  # the module, not the package's function

    folder = repaired("double_bottom")
    started, log, ended = tmp_path / "started", tmp_path / "children", tmp_path / "ended"
    real_child = groups._child

    def first_one_slow(*args, **kwargs):
        try:
            os.close(os.open(started, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            slow = True
        except FileExistsError:
            slow = False
        with open(log, "a") as out:
            out.write(f"{clock()} {int(slow)}\n")
        if slow:
            time.sleep(2.0)
        return real_child(*args, **kwargs)

    sleeper = subprocess.Popen([sys.executable, "-c", (
        "import os, sys, time\n"
        "give_up = time.monotonic() + 120\n"
        "while not os.path.exists(sys.argv[1]) and time.monotonic() < give_up: time.sleep(0.01)\n"
        "time.sleep(0.2)\n"
        "open(sys.argv[2], 'w').write(str(time.clock_gettime(time.CLOCK_BOOTTIME)))\n"), str(started), str(ended)])
    try:
        beside = BusyBeside(sleeper.pid)
        monkeypatch.setattr(groups, "_child", first_one_slow)
        if not pidfd:
            monkeypatch.delattr(os, "pidfd_open", raising=False)
        monkeypatch.setattr(run, "BusyBeside", lambda pid: beside)
        # the structured faces on planes in groups too, not meshed in the worker: two groups at least
        result = mesh_folder(folder, jobs=2, isolated=False, extra={"transfinite_here": 0})
    finally:
        sleeper.kill()
        sleeper.wait()
    entries = sorted((float(t), slow == "1") for t, slow in (line.split() for line in log.read_text().splitlines()))
    assert len(entries) == result.stats["face_groups"] >= 2 and entries[0][1]
    beside_ended = float(ended.read_text())
    assert entries[0][0] < beside_ended < entries[1][0] < entries[0][0] + 1.5
    assert result.stats["groups_at_once_max"] == 2
    assert beside._end_signal is None  # closed when the groups were done


def test_the_scheduler_does_not_wait_while_a_pending_group_has_a_core():
    """The process beside may end between the children's start and the wait: with a core
    free and a group pending, the scheduler goes round again at once rather than waiting
    on its children alone (the next group then waited for the first to end)."""
    from mesher.engines.gmsh.groups import _waited_on

    gone = BusyBeside(None)  # no process beside: every core is free
    assert _waited_on({"a": 1}, ["next"], gone, 2) == (["a"], 0.0)
    assert _waited_on({"a": 1, "b": 2}, ["next"], gone, 2) == (["a", "b"], None)  # no core: wait on the children
    assert _waited_on({"a": 1}, [], gone, 2) == (["a"], None)  # nothing pending
