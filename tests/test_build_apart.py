"""The webs' local splits shared with a forked child (`shipcad.repair.build_apart`): the
same BREP and manifest, byte for byte, whichever process split a web; a child that dies
leaves its webs to the repair; a web that cannot be split fails the build as it would
have, the first in id order."""
from __future__ import annotations

import os

import pytest

from shipcad import api
from shipcad.errors import GeometryError
from shipcad.outputs import write_brep
from shipcad.repair import build_apart, pipeline, webs

from conftest import FIXTURES, reference_file

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="the webs go to a forked child")


def _repair(path, tmp_path):
    model, _ = api.load(path)
    repaired = pipeline.repair(model)
    brep = tmp_path / f"{path.stem}-{len(list(tmp_path.iterdir()))}.brep"
    write_brep(brep, repaired.shape)
    return brep.read_bytes(), repaired.manifest.dumps()


def _here_only(monkeypatch):
    """Every web packed and unpacked, as on a large model, all in this process."""
    monkeypatch.setattr(build_apart, "APART_FROM_SECONDS", 0.0)
    monkeypatch.setattr(build_apart, "can_fork", lambda: False)


def _all_to_the_child(monkeypatch) -> list:
    """Every web split by the child; the answers the parent heard, for the test to look at."""
    heard = []
    results = build_apart.WebsApart.results

    def spy(self):
        heard.append(results(self))
        return heard[-1]

    monkeypatch.setattr(build_apart, "APART_FROM_SECONDS", 0.0)
    monkeypatch.setattr(build_apart, "can_fork", lambda: True)  # whatever this machine's cores and memory
    monkeypatch.setattr(build_apart.WebQueue, "take_front", lambda self: None)
    monkeypatch.setattr(build_apart.WebsApart, "results", spy)
    return heard


MODELS = ["double_bottom", "double_bottom_dirty", "grid_4x4", "deck_panel_dirty", "warped_patch_dirty"]


@pytest.mark.parametrize("name", MODELS)
def test_webs_split_by_the_child_give_the_same_bytes(name, monkeypatch, tmp_path):
    with monkeypatch.context() as here:
        _here_only(here)
        expected = _repair(FIXTURES / f"{name}.json", tmp_path)
    heard = _all_to_the_child(monkeypatch)
    got = _repair(FIXTURES / f"{name}.json", tmp_path)
    assert len(heard) == 1 and heard[0] is not None
    built, failed = heard[0]
    model, _ = api.load(FIXTURES / f"{name}.json")
    assert sorted(built) == sorted(i for i, p in model.plates.items() if p.kind == "web") and not failed
    assert all(isinstance(p, build_apart.PackedWeb) for pieces, _ in built.values() for p in pieces)
    assert got == expected


@pytest.mark.parametrize("name", ["G1", "W1"])
def test_reference_webs_split_by_the_child_give_the_same_bytes(name, monkeypatch, tmp_path):
    path = reference_file(name)
    with monkeypatch.context() as here:
        _here_only(here)
        expected = _repair(path, tmp_path)
    heard = _all_to_the_child(monkeypatch)
    assert _repair(path, tmp_path) == expected
    model, _ = api.load(path)
    assert heard and heard[0] is not None and len(heard[0][0]) == sum(p.kind == "web" for p in model.plates.values()) > 0


def test_a_packed_web_answers_as_its_split(monkeypatch):
    """The child's web: the same strips, and the same images of its edges as the split's history."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_VERTEX
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.TopTools import TopTools_IndexedMapOfShape

    from shipcad.repair.fuse import compound, sub_shapes

    model, _ = api.load(FIXTURES / "double_bottom.json")
    _here_only(monkeypatch)
    pieces, *_ = pipeline.build_pieces(model)
    web = next(p for p in pieces if p.role == "web_strip" and p.stiffener_edges)

    def ends(edge):
        return sorted(tuple(round(c, 9) for c in BRep_Tool.Pnt_s(TopoDS.Vertex_s(v)).Coord())
                      for v in sub_shapes(edge, TopAbs_VERTEX))

    back = build_apart.unpack(build_apart.pack(web))
    assert isinstance(back.local, build_apart.KnownImages)
    assert (back.entity, back.role, back.strip_heights, back.web) == (web.entity, web.role, web.strip_heights, web.web)
    assert len(back.faces) == len(web.faces) and len(back.split_edges) == len(web.split_edges)
    sent = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(compound([web.shape, web.original, *web.split_edges, *web.stiffener_edges]), sent)
    asked = list(zip(sub_shapes(web.original, TopAbs_EDGE) + web.split_edges + web.stiffener_edges,
                     sub_shapes(back.original, TopAbs_EDGE) + back.split_edges + back.stiffener_edges))
    for before, after in asked:
        assert ends(before) == ends(after)
        # what the split made of it, less any part outside what was sent (in no argument of the fuse)
        was = [(ends(e), e.Orientation()) for e in web.local.images(before) if sent.Contains(e)]
        assert [(ends(e), e.Orientation()) for e in back.local.images(after)] == was


def test_a_child_that_dies_leaves_its_webs_here(monkeypatch, tmp_path):
    path = FIXTURES / "double_bottom.json"
    with monkeypatch.context() as here:
        _here_only(here)
        expected = _repair(path, tmp_path)
    parent = os.getpid()
    heard = []
    results = build_apart.WebsApart.results
    split = pipeline.web_pieces

    def slow_here(*args, **kwargs):
        if os.getpid() == parent:  # so that the child surely takes a web before the queue is empty
            import time
            time.sleep(0.3)
        return split(*args, **kwargs)

    pack = build_apart.pack

    def die(piece):
        if os.getpid() != parent:
            os._exit(9)
        return pack(piece)

    monkeypatch.setattr(build_apart, "APART_FROM_SECONDS", 0.0)
    monkeypatch.setattr(build_apart, "can_fork", lambda: True)
    monkeypatch.setattr(pipeline, "web_pieces", slow_here)
    monkeypatch.setattr(build_apart, "pack", die)
    monkeypatch.setattr(build_apart.WebsApart, "results", lambda self: heard.append(results(self)) or heard[-1])
    assert _repair(path, tmp_path) == expected
    assert heard == [None]


@pytest.mark.parametrize("child_takes_all", [False, True])
def test_a_web_that_cannot_be_split_fails_the_build_first_in_id_order(child_takes_all, monkeypatch):
    model, _ = api.load(FIXTURES / "double_bottom.json")
    web_ids = sorted(i for i, p in model.plates.items() if p.kind == "web")
    bad = {web_ids[2], web_ids[-2]}
    split = pipeline.web_pieces

    def failing(plate, *args, **kwargs):
        if plate.id in bad:
            raise GeometryError("the split lines miss the face")
        return split(plate, *args, **kwargs)

    monkeypatch.setattr(pipeline, "web_pieces", failing)
    if child_takes_all:
        _all_to_the_child(monkeypatch)
    else:
        monkeypatch.setattr(build_apart, "APART_FROM_SECONDS", 0.0)
    with pytest.raises(GeometryError, match=rf"building the plates: plate {web_ids[2]}: the split lines miss the face$"):
        pipeline.repair(model)


def test_no_shared_lock_no_child_the_same_bytes(monkeypatch, tmp_path):
    """Where the system gives no shared semaphore, the webs are all split here."""
    import multiprocessing.context

    path = FIXTURES / "deck_panel_dirty.json"
    with monkeypatch.context() as here:
        _here_only(here)
        expected = _repair(path, tmp_path)

    def no_semaphore(self, *args, **kwargs):
        raise OSError(38, "Function not implemented")

    monkeypatch.setattr(build_apart, "APART_FROM_SECONDS", 0.0)
    monkeypatch.setattr(build_apart, "can_fork", lambda: True)
    monkeypatch.setattr(multiprocessing.context.BaseContext, "Lock", no_semaphore)
    forked = []
    monkeypatch.setattr(build_apart.WebsApart, "__init__", lambda self, *a: forked.append(a))
    assert _repair(path, tmp_path) == expected and not forked


def test_the_queue_gives_each_web_once_from_both_ends():
    queue = build_apart.WebQueue([3, 5, 8, 13, 21], shared=True)
    taken = [queue.take_front(), queue.take_back(), queue.take_back(), queue.take_front(), queue.take_front()]
    assert taken == [3, 21, 13, 5, 8] and queue.take_front() is None and queue.take_back() is None
    assert queue.taken() == 5
    assert webs.web_pieces is pipeline.web_pieces  # the tests above patch the one the build calls


def test_a_plate_that_fails_comes_before_the_other_pieces_failing(monkeypatch):
    """The cuts across flanges are built while the child splits webs, but as before a
    plate's failure is the one reported; theirs only when every plate was built."""
    model, _ = api.load(FIXTURES / "double_bottom.json")
    web_ids = sorted(i for i, p in model.plates.items() if p.kind == "web")
    split = pipeline.web_pieces

    def cuts_fail(*args):
        raise GeometryError("flange cut: no flange")

    def failing(plate, *args, **kwargs):
        if plate.id == web_ids[-1]:
            raise GeometryError("the split lines miss the face")
        return split(plate, *args, **kwargs)

    monkeypatch.setattr(build_apart, "APART_FROM_SECONDS", 0.0)
    monkeypatch.setattr(pipeline, "flange_cuts", cuts_fail)
    with pytest.raises(GeometryError, match="flange cut: no flange$"):
        pipeline.build_pieces(model)
    monkeypatch.setattr(pipeline, "web_pieces", failing)
    with pytest.raises(GeometryError, match=rf"^plate {web_ids[-1]}: the split lines miss the face$"):
        pipeline.build_pieces(model)


def test_one_core_splits_every_web_here_with_the_same_bytes(monkeypatch, tmp_path):
    """A process allowed one core forks no child, and gives the bytes it gives with one."""
    path = FIXTURES / "grid_4x4.json"
    heard = _all_to_the_child(monkeypatch)
    with_child = _repair(path, tmp_path)
    assert len(heard) == 1
    monkeypatch.undo()
    monkeypatch.setattr(build_apart, "APART_FROM_SECONDS", 0.0)
    forked = []
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    monkeypatch.setattr(build_apart.WebsApart, "__init__", lambda self, *a: forked.append(a))
    assert not build_apart.can_fork()
    assert _repair(path, tmp_path) == with_child and not forked
