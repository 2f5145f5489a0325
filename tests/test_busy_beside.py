"""One face group fewer at once while another process works on the same cores (issue 10):
`shipcad run`'s repair child writes the STEP while the mesher meshes, and two groups
beside it made three CPU-bound processes on two cores, whose CPU grew by a third. The
mesh does not depend on how many groups run at once."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mesher.isolated import start_worker
from mesher.resources import BusyBeside
from mesher.run import mesh_folder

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
    free = mesh_folder(folder, jobs=2)
    assert free.stats["face_groups"] >= 2 and free.stats["groups_at_once_max"] == 2
    sleeper = _sleeper()
    try:
        worker = start_worker("gmsh-pp")
        worker.busy_beside = BusyBeside(sleeper.pid)
        busy = mesh_folder(folder, jobs=2, worker=worker)
    finally:
        sleeper.kill()
        sleeper.wait()
    assert busy.stats["groups_at_once_max"] == 1
    for name in ("nodes", "quads", "trias", "beams", "quad_group", "tria_group", "beam_group", "quad_face"):
        x, y = getattr(free.mesh, name), getattr(busy.mesh, name)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name
