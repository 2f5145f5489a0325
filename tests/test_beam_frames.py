"""The beams' frames (`mesher.build.beam_frames`: the way each web stands, where its
flange points, its offset from the plate's mid-plane) worked out for all beams at once
give the bits of the definition, one beam at a time."""
from __future__ import annotations

import numpy as np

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


def test_all_beams_at_once_give_the_bits_of_one_at_a_time(tmp_path):
    data = profiled_deck()
    data["rods"][1]["side"] = [0, 0, 1]  # a web standing on the side asked for
    data["rods"][3]["flange"] = [0, -1, 0]  # a flange pointing where asked
    top, foot = max(p["id"] for p in data["points"]) + 1, max(p["id"] for p in data["points"]) + 2
    data["points"] += [{"id": top, "xyz": [3000, 500, 0]}, {"id": foot, "xyz": [3000, 500, -1500]}]
    data["rods"].append({"id": max(r["id"] for r in data["rods"]) + 1, "points": [top, foot], "kind": "pillar"})
    # turned about a skew axis, so that no vector lies along an axis and the order of a
    # sum shows in its last bits
    turn = _rotation(np.array([1.0, 2.0, 3.0]), 0.7)
    for point in data["points"] + data.get("response_points", []):
        point["xyz"] = (turn @ np.asarray(point["xyz"], float)).tolist()
    for rod in data["rods"]:
        for key in ("side", "flange"):
            if key in rod:
                rod[key] = (turn @ np.asarray(rod[key], float)).tolist()
    folder = mesh_dictionary(tmp_path, data, name="frames")
    manifest = read_manifest(folder)
    assert any(r.kind == "pillar" for r in manifest.rods)  # a beam on no plate too
    mesh = mesh_folder(folder, isolated=False, jobs=1).mesh
    shells = build._Shells(mesh.nodes, mesh.quads, mesh.quad_face, mesh.trias, mesh.tria_face)
    found = build.beam_frames(manifest, shells, mesh.beams, mesh.beam_edge)
    expected = _one_by_one(manifest, shells, mesh.beams, mesh.beam_edge)
    assert len(mesh.beams) > 50
    for got, wanted in zip(found, expected):
        assert got.tobytes() == wanted.tobytes()
    # and the mesh's own frames are these
    assert mesh.beam_web.tobytes() == found[0].tobytes() and mesh.beam_flange.tobytes() == found[1].tobytes()
