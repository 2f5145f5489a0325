import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference"
FIXTURES = ROOT / "fixtures"

REFERENCE_AREA_M2 = {"G1": 190.805, "G2": 39.471, "W1": 23.231}


def reference_file(name: str) -> Path:
    path = REFERENCE / f"{name}.json"
    if not path.exists():
        pytest.skip(f"../shared/reference/{name}.json is not here")
    return path


def square_panel(**overrides) -> dict:
    """A 2000 x 1000 deck plate with a 400 mm web standing on it: the smallest structure."""
    doc = {
        "format": "shipcad", "version": 1, "name": "panel",
        "points": [
            {"id": 1, "xyz": [0, 0, 0]}, {"id": 2, "xyz": [2000, 0, 0]},
            {"id": 3, "xyz": [2000, 1000, 0]}, {"id": 4, "xyz": [0, 1000, 0]},
            {"id": 5, "xyz": [0, 500, 0]}, {"id": 6, "xyz": [2000, 500, 0]},
            {"id": 7, "xyz": [2000, 500, -400]}, {"id": 8, "xyz": [0, 500, -400]},
            {"id": 9, "xyz": [0, 250, 0]}, {"id": 10, "xyz": [2000, 250, 0]},
        ],
        "plates": [
            {"id": 1, "corners": [1, 2, 3, 4], "thickness": 10},
            {"id": 2, "corners": [8, 7, 6, 5], "kind": "web", "thickness": 8,
             "openings": [{"x": 1000, "y": 200, "a": 200, "b": 0, "r": 60}]},
        ],
        "rods": [{"id": 1, "points": [9, 10]}],
        "response_points": [{"id": 1, "xyz": [500, 800, 0]}],
        "mesh": {"target_size": 100},
    }
    doc.update(overrides)
    return doc


def legacy_panel(frame: bool = True, distances: list | None = None) -> dict:
    """`square_panel` as a legacy pyREMAKEmsh dictionary: deck plate Surfaces 0, a web at
    y = 500 in 4 strips (Surfaces/WebSurfaces 1-4 on points 4-13) with, if `frame`, its
    holed frame SurfacesWithHoles 5; stiffener 0, imprint edge 0, response point 0."""
    pts = {"0": [0, 0, 0], "1": [2000, 0, 0], "2": [2000, 1000, 0], "3": [0, 1000, 0]}
    for k in range(5):
        pts[str(4 + k)] = [0, 500, -100 * k]
        pts[str(9 + k)] = [2000, 500, -100 * k]
    pts.update({"14": [0, 250, 0], "15": [2000, 250, 0], "16": [1500, 0, 0], "17": [1500, 1000, 0]})
    strips = {str(1 + k): [4 + k, 9 + k, 10 + k, 5 + k] for k in range(4)}
    doc = {
        "Points": pts,
        "Surfaces": {"0": [0, 1, 2, 3], **{k: list(v) for k, v in strips.items()}},
        "WebSurfaces": strips,
        "Stiffeners": {"0": [14, 15]},
        "Edges": {"0": [16, 17]},
        "PointsForResponse": {"0": [500, 800, 0]},
        "MeshMinSize": 20,
        "MeshMaxSize": 200,
    }
    if frame:
        doc["SurfacesWithHoles"] = {"5": {"id": 5, "thickness": 8.0, "noneWebFlange": "Web", "nodesId": [4, 9, 13, 8],
                                          "holes": [{"x": 1000.0, "y": 200.0, "phi": 0.0, "a": 200.0, "b": 0.0,
                                                     "r": 60.0}]}}
    if distances is not None:
        doc["DistancesForMeshSize"] = distances
    return doc


@pytest.fixture
def write_doc(tmp_path):
    def write(doc, name="input.json"):
        path = tmp_path / name
        path.write_text(json.dumps(doc))
        return path

    return write


@pytest.fixture(scope="module")
def repaired(tmp_path_factory):
    """fixture name -> its repaired folder (geometry.brep + manifest.json), made once per module."""
    from shipcad.api import repair_file

    cache = {}

    def get(name: str) -> Path:
        if name not in cache:
            folder = tmp_path_factory.mktemp(name)
            repair_file(FIXTURES / f"{name}.json", folder, force=True)
            cache[name] = folder
        return cache[name]

    return get


def child_pids(pid: int, living_only: bool = False) -> list[int]:
    """The processes whose parent is `pid` (from /proc); with `living_only`, not zombies."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[1] == str(pid) and not (living_only and fields[0] == "Z"):
                out.append(int(entry))
    return out


def without_a_vertex_point(source: Path, folder: Path) -> Path:
    """A copy of the repaired folder `source` in `folder` whose BREP is complete but has a
    vertex record without its point (gmsh's reader crashes on it: SIGSEGV), under a
    manifest digest that lies (it vouches for the damaged bytes). Returns the BREP."""
    import hashlib
    import shutil

    shutil.copytree(source, folder)
    brep = folder / "geometry.brep"
    data = brep.read_bytes()
    at = data.index(b"\nVe\n") + len(b"\nVe\n")
    tolerance_end = data.index(b"\n", at) + 1
    point_end = data.index(b"\n", tolerance_end) + 1
    brep.write_bytes(data[:tolerance_end] + data[point_end:])
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["valid_brep_sha256"] = hashlib.sha256(brep.read_bytes()).hexdigest()
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return brep
