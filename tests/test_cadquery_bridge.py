"""The repaired model handed to cadquery: one named part per plate, rod and load point."""
from __future__ import annotations

from pathlib import Path

import pytest

from mesher import manifest as manifest_io
from shipcad.api import repair_file
from shipcad.cadquery_bridge import repaired_parts

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def repaired(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("bridge") / "deck"
    repair_file(ROOT / "fixtures" / "deck_panel.json", folder)
    return folder


def test_parts_follow_the_manifest(repaired):
    manifest = manifest_io.read(repaired / "manifest.json")
    parts = repaired_parts(repaired)
    plates = {min(s.id for s in f.sources if s.kind == "plate") for f in manifest.faces}
    rods = {e.rod for e in manifest.edges if e.rod is not None}
    points = {s.id for v in manifest.vertices for s in v.sources if s.kind == "response_point"}
    assert [p for p in parts if p.startswith("plate:")] == [f"plate:{i}" for i in sorted(plates)]
    assert {p for p in parts if p.startswith("rod:")} == {f"rod:{i}" for i in rods}
    assert {p for p in parts if p.startswith("point:")} == {f"point:{i}" for i in points}
    assert sum(len(p["shapes"]) for p in parts.values() if p["kind"] == "plate") == len(manifest.faces)


def test_a_cadquery_assembly_with_the_brep_faces(repaired):
    cq = pytest.importorskip("cadquery")
    from shipcad.cadquery_bridge import ROLE_COLOURS, repaired_assembly

    manifest = manifest_io.read(repaired / "manifest.json")
    assy = repaired_assembly(repaired)
    names = [child.name for child in assy.children]
    assert names == list(repaired_parts(repaired))
    compound = assy.toCompound()
    assert len(compound.Faces()) == len(manifest.faces)
    web = next(f for f in manifest.faces if f.role == "web_strip")
    web_part = assy.objects[f"plate:{min(s.id for s in web.sources)}"]
    assert web_part.color.toTuple()[:3] == pytest.approx(ROLE_COLOURS["web_strip"], abs=1e-6)
    assert isinstance(web_part.obj, cq.Compound)
    total = sum(f.Area() for f in compound.Faces())
    assert total == pytest.approx(sum(f.area for f in manifest.faces), rel=1e-6)
