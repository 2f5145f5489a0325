"""The fuse's result is checked valid in a child while the repair describes it
(`shipcad.repair.validity`): the same files as checking it at once, and a verdict of no,
or a child that dies, still gives the repair it would have given."""
from __future__ import annotations

import os

import pytest

from shipcad import api
from shipcad.outputs import write_brep
from shipcad.repair import pipeline, validity

from conftest import FIXTURES

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="the check goes to a forked child")


def _repair(name: str, tmp_path):
    model, _ = api.load(FIXTURES / f"{name}.json")
    repaired = pipeline.repair(model)
    brep = tmp_path / f"{name}-{len(list(tmp_path.iterdir()))}.brep"
    write_brep(brep, repaired.shape)
    return brep.read_bytes(), repaired.manifest.dumps(), repaired.report


@pytest.fixture(scope="module")
def at_once(tmp_path_factory):
    return _repair("double_bottom", tmp_path_factory.mktemp("at_once"))


def _checked_apart(monkeypatch) -> list:
    """Every shape checked in a child; the verdicts made, for the test to look at."""
    made = []
    original = validity.check_meanwhile

    def spy(shape, parallel=True):
        made.append(original(shape, parallel))
        return made[-1]

    monkeypatch.setattr(validity, "APART_FROM_FACES", 1)
    monkeypatch.setattr(pipeline, "check_meanwhile", spy)
    return made


def test_small_models_are_checked_at_once(at_once):
    brep, manifest, report = at_once
    assert report["valid"] is True and report["fuse"]["runs"] == 1
    faces = report["counts"]["output"]["faces"]
    assert 0 < faces < validity.APART_FROM_FACES  # so the files above come from the check at once


def test_checked_in_a_child_the_files_are_the_same(monkeypatch, tmp_path, at_once):
    made = _checked_apart(monkeypatch)
    brep, manifest, report = _repair("double_bottom", tmp_path)
    assert len(made) == 1 and made[0].apart and made[0].known is True
    assert made[0].pid == 0 and made[0].reader == -1  # heard and reaped
    assert (brep, manifest) == at_once[:2]
    assert report["valid"] is True and report["fuse"] == at_once[2]["fuse"]


def test_a_verdict_of_no_goes_on_as_the_check_at_once_would(monkeypatch, tmp_path, at_once):
    """The child says no: the repair goes on from that fuse as `fuse_until_valid` does
    after a failed check (the edges' tolerances looked at, the shape checked again here)
    and describes it again."""
    made = _checked_apart(monkeypatch)
    parent = os.getpid()
    real = validity.is_valid
    monkeypatch.setattr(validity, "is_valid", lambda shape, parallel=True: os.getpid() == parent and real(shape, parallel))
    checked_here = []
    monkeypatch.setattr(pipeline, "is_valid", lambda shape, parallel=True: checked_here.append(1) or real(shape, parallel))
    brep, manifest, report = _repair("double_bottom", tmp_path)
    assert made[0].apart and made[0].known is False
    assert checked_here == [1]  # once more, here, after the tolerances were looked at
    assert (brep, manifest) == at_once[:2]
    assert report["valid"] is True and report["fuse"] == at_once[2]["fuse"]


def test_a_child_that_dies_unheard_leaves_the_check_to_this_process(monkeypatch, tmp_path, at_once):
    made = _checked_apart(monkeypatch)
    parent = os.getpid()
    real = validity.is_valid

    def dies_in_the_child(shape, parallel=True):
        if os.getpid() != parent:
            os._exit(9)
        return real(shape, parallel)

    monkeypatch.setattr(validity, "is_valid", dies_in_the_child)
    brep, manifest, report = _repair("double_bottom", tmp_path)
    assert made[0].apart and made[0].known is True and made[0].pid == 0
    assert (brep, manifest) == at_once[:2] and report["valid"] is True


def test_a_failing_description_ends_the_child(monkeypatch, tmp_path):
    made = _checked_apart(monkeypatch)

    def fails(*args, **kwargs):
        raise RuntimeError("describe failed")

    monkeypatch.setattr(pipeline, "describe", fails)
    with pytest.raises(RuntimeError, match="describe failed"):
        _repair("deck_panel", tmp_path)
    assert made[0].apart and made[0].pid == 0 and made[0].reader == -1
    with pytest.raises(ChildProcessError):
        os.waitpid(-1, os.WNOHANG)  # no child left behind
