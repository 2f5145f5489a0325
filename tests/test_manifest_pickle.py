"""A manifest crosses processes by pickle (the repair child to `run`, `run` to the meshing
process): each entity pickles as a call of its class with its fields' values
(`manifest._pickled_by_fields`), which must give back the same manifest, its shared
source objects shared still."""
from __future__ import annotations

import copy
import pickle
from dataclasses import fields

from conftest import FIXTURES
from mesher import manifest as manifest_io


def test_a_repaired_manifest_comes_back_the_same_through_pickle(repaired):
    manifest = manifest_io.read(repaired("double_bottom") / "manifest.json")
    back = pickle.loads(pickle.dumps(manifest, protocol=pickle.HIGHEST_PROTOCOL))
    assert back == manifest and back.dumps() == manifest.dumps()
    webs = [f for f in back.faces if f.web is not None]
    assert webs and all(isinstance(f.web, manifest_io.WebStrip) for f in webs)
    # one object per distinct source, as `from_dict` shares them, and still after the trip
    by_key = {}
    for entity in back.faces + back.edges + back.vertices:
        for s in entity.sources:
            assert by_key.setdefault((s.kind, s.id), s) is s
    assert len(by_key) < sum(len(e.sources) for e in back.faces + back.edges + back.vertices)
    # the entities travel as rows of field values (`Manifest.__reduce__`): each comes back as its class
    assert [type(e) for e in back.faces + back.edges + back.vertices] == \
        [type(e) for e in manifest.faces + manifest.edges + manifest.vertices]
    assert copy.deepcopy(manifest) == manifest
    empty = manifest_io.Manifest(manifest.units, manifest.tolerance, manifest.sizes, [], [], [])
    assert pickle.loads(pickle.dumps(empty)) == empty


def test_every_field_of_an_entity_is_carried():
    for cls in (manifest_io.FaceEntry, manifest_io.EdgeEntry, manifest_io.VertexEntry):
        names = [f.name for f in fields(cls)]
        values = {}
        for k, name in enumerate(names):  # a value of its own in every field, however many there are
            values[name] = [k, k + 0.5] if name not in ("index",) else 7
        entity = cls(**values)
        back = pickle.loads(pickle.dumps(entity))
        assert [getattr(back, n) for n in names] == [getattr(entity, n) for n in names], cls.__name__
    assert pickle.loads(pickle.dumps(manifest_io.WebStrip(3, 2, 4))) == manifest_io.WebStrip(3, 2, 4)


def test_a_manifest_received_pickled_is_read_only_when_asked(repaired):
    """The command keeps the repair child's manifest as the bytes it came as
    (`ReceivedManifest`) until the mesh is back: meanwhile it answers the model's name,
    the BREP's name and the element budget from its summary, and hands the same bytes to
    the meshing process; read, it is the manifest the child sent, and goes on as itself."""
    from mesher.budget import estimate_elements

    manifest = manifest_io.read(repaired("double_bottom") / "manifest.json")
    data = manifest_io.to_pickle(manifest)
    received = manifest_io.ReceivedManifest(data, manifest_io.summary(manifest))
    received = pickle.loads(pickle.dumps(received))  # it crosses a pipe as it is sent
    assert received.model == manifest.model and received.geometry == manifest.geometry
    for size in (None, 37.0, 250.0):
        assert estimate_elements(received, size) == estimate_elements(manifest, size) > 0
    assert received._manifest is None  # nothing of the above read it
    job = {"manifest": manifest_io.for_job(received), "brep": "geometry.brep"}
    assert isinstance(job["manifest"], manifest_io.PickledManifest) and job["manifest"].data == data
    payload = pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL)
    assert data in payload  # the bytes as they came, not a second pickling
    assert pickle.loads(payload)["manifest"] == manifest
    back = manifest_io.loaded(received)
    assert back == manifest and back.dumps() == manifest.dumps()
    assert manifest_io.loaded(received) is back and received._data is None  # read once, its bytes let go
    assert manifest_io.for_job(received) is back  # read, it goes as itself
    assert manifest_io.loaded(manifest) is manifest and manifest_io.for_job(manifest) is manifest


def _lists_by_content(manifest):
    """(content -> the list objects of that content) over every entity's sources, roles
    and embedded edges and vertices."""
    found = {}
    for face in manifest.faces:
        for lst in (face.sources, face.embedded_edges, face.embedded_vertices):
            found.setdefault(tuple(lst), {})[id(lst)] = lst
    for entity in manifest.edges + manifest.vertices:
        for lst in (entity.sources, entity.roles):
            found.setdefault(tuple(lst), {})[id(lst)] = lst
    return found


def test_equal_lists_are_one_list_read_made_and_carried(repaired):
    """Every entity's sources, roles and embedded edges and vertices are one list per
    distinct content (`share_equal_lists`) as the file is read, as the repair makes them
    and after a pickle's trip, and the manifest says what it said unshared."""
    from shipcad import api

    folder = repaired("double_bottom")
    read = manifest_io.read(folder / "manifest.json")
    model, _ = api.load(FIXTURES / "double_bottom.json")
    made = api.repair(model).manifest
    back = pickle.loads(pickle.dumps(made, protocol=pickle.HIGHEST_PROTOCOL))
    for manifest in (read, made, back):
        by_content = _lists_by_content(manifest)
        assert all(len(objects) == 1 for objects in by_content.values())
        assert len(by_content) < 0.2 * (3 * len(manifest.faces) + 2 * (len(manifest.edges) + len(manifest.vertices)))
    # the in-process repair's manifest has no digest nor STEP faces: its files are not written
    assert (made.faces, made.edges, made.vertices) == (read.faces, read.edges, read.vertices)
    assert back.dumps() == made.dumps() and read.dumps() == (folder / "manifest.json").read_text()
    unshared = copy.deepcopy(read)
    for entity in unshared.faces + unshared.edges + unshared.vertices:
        entity.sources = list(entity.sources)
    assert len({id(f.sources) for f in unshared.faces}) == len(unshared.faces)
    assert manifest_io.share_equal_lists(unshared) is unshared and unshared.dumps() == read.dumps()
    assert all(len(objects) == 1 for objects in _lists_by_content(unshared).values())
