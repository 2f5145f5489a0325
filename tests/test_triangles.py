"""Triangular plates are cut from their incentre into three four-sided faces
(`shipcad.repair.triangles`), and meshed that way their quads are nearer square."""
from __future__ import annotations

import json

import numpy as np

import metrics
from fixtures.generators import _Builder
from mesher import manifest as manifest_io
from mesher.run import mesh_folder


def _triangle(name: str, size: float = 50.0) -> dict:
    """W1's plate 26 (1319 x 1115 x 1046 mm, angles 55, 50 and 75 degrees), flat."""
    b = _Builder(name, mesh={"target_size": size})
    a, c = np.radians(55), np.radians(50)
    ac = 1319 * np.sin(c) / np.sin(np.pi - a - c)
    b.plate([(0, 0, 0), (1319, 0, 0), (ac * np.cos(a), ac * np.sin(a), 0)], "regular", 10)
    return b.build()


def _repair(tmp_path, data: dict, monkeypatch=None, split: bool = True):
    from shipcad.api import repair_file
    from shipcad.repair import triangles

    if not split:
        monkeypatch.setattr(triangles, "INRADIUS_SIZES", 1e9)
    source = tmp_path / f"{data['name']}.json"
    source.write_text(json.dumps(data))
    folder = tmp_path / ("split" if split else "whole")
    repair_file(source, folder, force=True)
    return folder


def _square_share(mesh) -> float:
    q = metrics.quality_summary(mesh.nodes, mesh.quads, mesh.trias)
    return q["xi"]


def test_a_triangle_becomes_three_kites_and_meshes_nearer_square(tmp_path, monkeypatch):
    split = _repair(tmp_path, _triangle("tri"))
    man = manifest_io.read(split / "manifest.json")
    assert len(man.faces) == 3 and all(f.sources[0].id == 1 for f in man.faces)
    cuts = [e for e in man.edges if "triangle_split" in e.roles]
    assert len(cuts) == 3
    # the three cuts meet at one vertex, the incentre, each as long as the inradius
    area = sum(f.area for f in man.faces)
    sides = [e.length for e in man.edges if "plate_boundary" in e.roles and "triangle_split" not in e.roles]
    radius = 2 * area / sum(sides)
    assert all(abs(e.length - radius) < 1e-3 * radius for e in cuts)
    # the split's own gain, without the mesher's relocation of inner nodes (mesher.relocate)
    with_cuts = mesh_folder(split, extra={"relocate": "none"}).mesh
    whole = _repair(tmp_path, _triangle("tri"), monkeypatch, split=False)
    assert len(manifest_io.read(whole / "manifest.json").faces) == 1
    without = mesh_folder(whole, extra={"relocate": "none"}).mesh
    print("xi whole", _square_share(without), "cut", _square_share(with_cuts))
    assert _square_share(with_cuts) > _square_share(without) + 10
    # with it, both gain (whole 70.9, cut 74.5) and the split still helps
    assert _square_share(mesh_folder(split).mesh) > _square_share(mesh_folder(whole).mesh)


def test_triangles_smaller_than_an_element_across_stay_whole(tmp_path):
    data = _triangle("small", size=400.0)  # incircle radius 324 mm, under 1.5 elements
    man = manifest_io.read(_repair(tmp_path, data) / "manifest.json")
    assert len(man.faces) == 1 and not any("triangle_split" in e.roles for e in man.edges)
