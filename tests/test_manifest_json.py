"""manifest.json is written a chunk of entities at a time (`Manifest.json_chunks`,
`shipcad.outputs.write_manifest`): the same text as the whole plain copy joined at once
(the layout spelled out here, `_one_line_per_entity`), without holding that copy and its
text at once."""
from __future__ import annotations

import copy
import io
import json
import tracemalloc

import pytest

from mesher import manifest as manifest_io
from shipcad.outputs import write_manifest


def _one_line_per_entity(data: dict) -> str:
    """The file's layout, spelled out as it was first written (one join of the whole copy)."""
    parts = []
    for key, value in data.items():
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            items = ",\n  ".join(json.dumps(v) for v in value)
            parts.append(f" {json.dumps(key)}: [\n  {items}\n ]")
        else:
            parts.append(f" {json.dumps(key)}: {json.dumps(value)}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


@pytest.mark.parametrize("per_chunk", [1, 3, 4096])
def test_the_chunks_make_the_text_of_the_whole_copy(repaired, per_chunk):
    manifest = manifest_io.read(repaired("double_bottom") / "manifest.json")
    whole = _one_line_per_entity(manifest.to_dict())
    assert manifest_io.entity_lines(manifest.to_dict()) == whole
    assert "".join(manifest.json_chunks(per_chunk=per_chunk)) == whole
    assert manifest.dumps() == whole
    assert manifest_io.from_dict(json.loads(whole)) == manifest
    assert (repaired("double_bottom") / "manifest.json").read_text() == whole  # as the repair wrote it


def test_empty_lists_and_sections_are_written_as_before(repaired):
    manifest = manifest_io.read(repaired("deck_panel") / "manifest.json")
    manifest.plates, manifest.rods, manifest.step = [], [], None  # an empty list is not a list of entities
    stream = io.StringIO()
    manifest.dump(stream)
    assert stream.getvalue() == _one_line_per_entity(manifest.to_dict())


def _large(manifest: manifest_io.Manifest, times: int) -> manifest_io.Manifest:
    big = copy.copy(manifest)
    big.faces = [copy.copy(f) for _ in range(times) for f in manifest.faces]
    big.edges = [copy.copy(e) for _ in range(times) for e in manifest.edges]
    big.vertices = [copy.copy(v) for _ in range(times) for v in manifest.vertices]
    return big


def _peak_while(work) -> int:
    tracemalloc.start()
    try:
        work()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_writing_holds_a_chunk_not_the_whole_manifest_twice(repaired, tmp_path):
    manifest = _large(manifest_io.read(repaired("double_bottom") / "manifest.json"), 40)
    assert len(manifest.faces) + len(manifest.edges) + len(manifest.vertices) > 40_000
    whole = _peak_while(lambda: (tmp_path / "whole.json").write_text(_one_line_per_entity(manifest.to_dict())))
    chunked = _peak_while(lambda: write_manifest(tmp_path / "manifest.json", manifest))
    assert (tmp_path / "manifest.json").read_text() == (tmp_path / "whole.json").read_text()
    assert chunked < whole / 8, (chunked, whole)
