"""What the mesh builder works out for many beams or sides at once gives the bits of
the definition, one at a time: the beams' frames (`mesher.build.beam_frames`: the way
each web stands, where its flange points, its offset from the plate's mid-plane) and
the nodes on each plate's sides (`plate_side_nodes`), on a deck turned about a skew
axis, so that no vector lies along an axis and the order of a sum shows in its last
bits."""
from __future__ import annotations

import numpy as np
import pytest

from mesher import build
from mesher.run import mesh_folder
from mesher.stage import read_manifest

from test_decks import mesh_dictionary, profiled_deck


def _one_by_one(manifest, shells, beams, beam_edge):
    """The frames as the definition reads, beam after beam."""
    rods = {r.id: r for r in manifest.rods}
    at = shells.elements_at(beams)
    nb = len(beams)
    web, flange, offset = np.zeros((nb, 3)), np.zeros((nb, 3)), np.zeros(nb)
    for i, (a, b) in enumerate(beams.tolist()):
        d = shells.nodes[b] - shells.nodes[a]
        d = d / np.linalg.norm(d)
        rod = rods.get(manifest.edge(int(beam_edge[i])).rod)
        on = at.get((min(a, b), max(a, b)), [])
        if on and (rod is None or rod.kind != "pillar"):
            e = min(on, key=lambda e: (*build._standing_rank(manifest, int(shells.face[e])), e))
            n = shells.normal[e] - (shells.normal[e] @ d) * d
            n /= np.linalg.norm(n)
            wanted = None if rod is None or rod.side is None else np.asarray(rod.side, float)
            web[i] = n if wanted is not None and float(n @ wanted) > 0 else -n
            offset[i] = manifest.face(int(shells.face[e])).thickness / 2.0
        else:
            web[i] = build.axis_rule_web(d)
        across = np.cross(d, web[i])
        if rod is not None and rod.flange is not None:
            toward = np.asarray(rod.flange, float)
        elif rod is not None and len(rod.points) == 2:
            toward = np.cross(np.subtract(rod.points[1], rod.points[0]).astype(float), web[i])
        else:
            toward = across
        flange[i] = across if float(across @ toward) >= 0 else -across
    return web, flange, offset


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


@pytest.fixture(scope="module")
def turned_deck(tmp_path_factory):
    """(manifest, mesh, shells) of the profiled deck with a web on the side asked for, a
    flange pointing where asked and a pillar, turned about a skew axis."""
    tmp_path = tmp_path_factory.mktemp("turned")
    data = profiled_deck()
    data["rods"][1]["side"] = [0, 0, 1]
    data["rods"][3]["flange"] = [0, -1, 0]
    top, foot = max(p["id"] for p in data["points"]) + 1, max(p["id"] for p in data["points"]) + 2
    data["points"] += [{"id": top, "xyz": [3000, 500, 0]}, {"id": foot, "xyz": [3000, 500, -1500]}]
    data["rods"].append({"id": max(r["id"] for r in data["rods"]) + 1, "points": [top, foot], "kind": "pillar"})
    turn = _rotation(np.array([1.0, 2.0, 3.0]), 0.7)
    for point in data["points"] + data.get("response_points", []):
        point["xyz"] = (turn @ np.asarray(point["xyz"], float)).tolist()
    for rod in data["rods"]:
        for key in ("side", "flange"):
            if key in rod:
                rod[key] = (turn @ np.asarray(rod[key], float)).tolist()
    folder = mesh_dictionary(tmp_path, data, name="turned")
    manifest = read_manifest(folder)
    mesh = mesh_folder(folder, isolated=False, jobs=1).mesh
    shells = build._Shells(mesh.nodes, mesh.quads, mesh.quad_face, mesh.trias, mesh.tria_face)
    return manifest, mesh, shells


def test_all_beams_at_once_give_the_bits_of_one_at_a_time(turned_deck):
    manifest, mesh, shells = turned_deck
    assert any(r.kind == "pillar" for r in manifest.rods)  # a beam on no plate too
    assert len(mesh.beams) > 50
    found = build.beam_frames(manifest, shells, mesh.beams, mesh.beam_edge)
    expected = _one_by_one(manifest, shells, mesh.beams, mesh.beam_edge)
    for got, wanted in zip(found, expected):
        assert got.tobytes() == wanted.tobytes()
    # and the mesh's own frames are these
    assert mesh.beam_web.tobytes() == found[0].tobytes() and mesh.beam_flange.tobytes() == found[1].tobytes()


def test_all_sides_at_once_give_the_nodes_of_one_at_a_time(turned_deck):
    manifest, mesh, shells = turned_deck
    nodes_of = build._plate_nodes(manifest, shells)
    tol = max(float(manifest.tolerance), 1e-3) + 1e-6
    expected = {}
    for entry in sorted(manifest.plates, key=lambda p: p.id):
        ids = nodes_of.get(entry.id, np.zeros(0, dtype=np.int64))
        xyz = shells.nodes[ids]
        corners = np.asarray(entry.corners, float)
        for k in range(len(corners)):
            p0, p1 = corners[k], corners[(k + 1) % len(corners)]
            seg = p1 - p0
            s = np.clip((xyz - p0) @ seg / max(float(seg @ seg), 1e-300), 0.0, 1.0)
            dist = np.linalg.norm(xyz - (p0 + s[:, None] * seg), axis=1)
            if np.any(dist <= tol):
                expected[(entry.id, k + 1)] = ids[dist <= tol]
    found = build.plate_side_nodes(manifest, shells)
    assert list(found) == list(expected) and len(found) >= 4 * len(manifest.plates) - 4
    assert all(found[key].tobytes() == expected[key].tobytes() for key in found)
