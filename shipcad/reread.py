"""Re-reading the repair's CAD files with tools we did not write: OCP (OCCT's own
readers and BRepCheck), plain gmsh (no manifest), netgen and FreeCAD.

Each reader runs in a child process of its own (gmsh and netgen bring their own
OpenCASCADE, FreeCAD is another program), takes a file (`.brep`, `.step`, `.iges`)
and returns what it saw as a plain dict:

- `faces`, `edges`, `vertices`: the entities it counts; `valid`: its own verdict
  (OCP and FreeCAD); `shells`;
- `free_mesh_edges` (gmsh, netgen): mesh edges used by exactly one surface element
  of its own mesh at one size. A crack where a junction was lost shows up here, and
  nowhere else (duplicate-node counts stay at 0);
- `points_missing`: how many of the given response points are not mesh nodes.

Used by `tests/test_step.py` and `bench/reread.py`.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

READERS = ("ocp", "freecad", "gmsh", "netgen")
NODE_TOLERANCE = 1e-3
"""A response point is a node when a node lies within this many mm of it."""

_FREE_EDGES = r"""
def free_edges_and_points(elements, coords, points, tol):
    import numpy as np
    pairs = []
    for conn in elements:
        k = conn.shape[1]
        for i in range(k):
            pairs.append(np.sort(np.stack([conn[:, i], conn[:, (i + 1) % k]], axis=1), axis=1))
    pairs = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    unique, counts = np.unique(pairs, axis=0, return_counts=True)
    missing = 0
    for p in points:
        if len(coords) == 0 or np.min(np.linalg.norm(coords - np.asarray(p), axis=1)) > tol:
            missing += 1
    free = unique[counts == 1]
    seen["free_edge_nodes"] = np.round(coords[free], 6).tolist()
    return int(len(free)), missing
"""

_GMSH = "seen = {}\n" + _FREE_EDGES + r"""
import json, sys
import numpy as np
import gmsh
path, size, points, tol = sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3]), float(sys.argv[4])
gmsh.initialize(["-noenv"], readConfigFiles=False)
gmsh.option.setNumber("General.Terminal", 0)
gmsh.open(path)
seen.update({"faces": len(gmsh.model.getEntities(2)), "edges": len(gmsh.model.getEntities(1)),
        "vertices": len(gmsh.model.getEntities(0))})
gmsh.option.setNumber("Mesh.MeshSizeMax", size)
gmsh.option.setNumber("Mesh.MeshSizeMin", size / 20)
gmsh.model.mesh.generate(2)
tags, xyz, _ = gmsh.model.mesh.getNodes()
index = {int(t): i for i, t in enumerate(tags)}
coords = np.asarray(xyz, dtype=float).reshape(-1, 3)
elements = []
for kind, _, nodes in zip(*gmsh.model.mesh.getElements(2)):
    k = gmsh.model.mesh.getElementProperties(kind)[3]
    conn = np.asarray(nodes, dtype=np.int64).reshape(-1, k)[:, : (3 if k in (3, 6) else 4)]
    elements.append(np.vectorize(index.get)(conn))
seen["free_mesh_edges"], seen["points_missing"] = free_edges_and_points(elements, coords, points, tol)
seen["elements"] = int(sum(len(c) for c in elements))
print("RESULT " + json.dumps(seen))
gmsh.finalize()
"""

_NETGEN = "seen = {}\n" + _FREE_EDGES + r"""
import json, sys
import numpy as np
from netgen.occ import OCCGeometry
import netgen.meshing as ngm
path, size, points, tol = sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3]), float(sys.argv[4])
ngm.SetMessageImportance(0)
geo = OCCGeometry(path)
seen.update({"faces": len(list(geo.faces)), "edges": len(list(geo.edges)), "vertices": len(list(geo.vertices))})
mesh = geo.GenerateMesh(maxh=size, quad_dominated=True)
coords = np.array(mesh.Coordinates(), dtype=float).reshape(-1, 3)
conn = np.array(mesh.Elements2D().NumPy()["nodes"], dtype=np.int64)
sides = np.count_nonzero(conn, axis=1)
elements = [conn[sides == k, :k] - 1 for k in (3, 4) if np.any(sides == k)]
seen["free_mesh_edges"], seen["points_missing"] = free_edges_and_points(elements, coords, points, tol)
seen["elements"] = int(len(conn))
print("RESULT " + json.dumps(seen))
"""

_FREECAD = r"""
import Part
s = Part.Shape()
s.read(PATH)
errors = 0
try:
    s.check(True)
except Exception as exc:
    errors = max(1, str(exc).count("\n"))
print("RESULT {\"faces\": %d, \"edges\": %d, \"vertices\": %d, \"shells\": %d, \"valid\": %s, \"check_errors\": %d}"
      % (len(s.Faces), len(s.Edges), len(s.Vertexes), len(s.Shells), "true" if s.isValid() else "false", errors))
"""

_OCP = r"""
import json, sys
sys.path.insert(0, SHIPCAD_ROOT)
from shipcad.reread import ocp_seen
print("RESULT " + json.dumps(ocp_seen(PATH)))
"""


def ocp_seen(path) -> dict:
    """What OCCT's own readers and BRepCheck_Analyzer see in the file (in this process)."""
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_SHELL, TopAbs_VERTEX

    from .cad_export import read_cad_file
    from .repair.fuse import shape_map

    shape, names = read_cad_file(path)
    seen = {key: shape_map(shape, kind).Extent() for key, kind in (
        ("faces", TopAbs_FACE), ("edges", TopAbs_EDGE), ("vertices", TopAbs_VERTEX), ("shells", TopAbs_SHELL))}
    seen["valid"] = bool(BRepCheck_Analyzer(shape).IsValid())
    if names is not None:
        seen["named_faces"] = sum(1 for n in names if n)
    return seen



def _run(command: list[str], timeout: float, cwd: str | None = None) -> dict:
    try:
        proc = subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=cwd)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:g} s"}
    line = next((l for l in proc.stdout.splitlines() if l.startswith("RESULT ")), None)
    if line is None:
        tail = (proc.stderr.strip().splitlines() or proc.stdout.strip().splitlines() or ["no output"])[-1]
        return {"error": f"exit {proc.returncode}: {tail[:200]}"}
    return json.loads(line[len("RESULT "):])


def available(reader: str) -> bool:
    if reader == "freecad":
        return shutil.which("freecadcmd") is not None
    if reader == "netgen":
        proc = subprocess.run([sys.executable, "-c", "import netgen.occ"], capture_output=True, timeout=120)
        return proc.returncode == 0
    return True


def reread(reader: str, path: str | Path, size: float, points=(), timeout: float = 600,
           reference: str | Path | None = None) -> dict:
    """What `reader` sees in the file at `path`; gmsh and netgen mesh it at `size` (mm)
    and say how many of `points` (xyz triples) are not nodes, and, given the
    `reference` BREP, how many free mesh edges are cracks (`cracks`: a node off every
    edge that bounds only one face of the reference)."""
    seen = _reread(reader, path, size, points, timeout)
    nodes = seen.pop("free_edge_nodes", None)
    if nodes is not None and reference is not None:
        seen["cracks"] = cracks(reference, nodes)
    return seen


CRACK_DISTANCE = 0.01
"""mm: a free mesh edge's node farther than this (or than the reference's loosest
tolerance: a reader may put an edge anywhere within it) from the reference's free
edges is on a crack."""


def cracks(reference: str | Path, free_edge_nodes) -> int:
    """How many free mesh edges (pairs of node positions) have a node off the free edges
    (edges of one face) of the `reference` BREP: the mesh is open where the model is not."""
    import numpy as np

    segments, loosest = _free_edge_polylines(str(reference))
    limit = max(CRACK_DISTANCE, 1.01 * loosest)
    pairs = np.asarray(free_edge_nodes, dtype=float).reshape(-1, 2, 3)
    if len(pairs) == 0:
        return 0
    if len(segments) == 0:
        return len(pairs)
    nodes, back = np.unique(pairs.reshape(-1, 3), axis=0, return_inverse=True)
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    off = np.empty(len(nodes), dtype=bool)
    for start in range(0, len(nodes), 256):
        p = nodes[start:start + 256, None, :]
        t = np.clip(np.einsum("nij,ij->ni", p - a, ab) / length2, 0.0, 1.0)
        d = np.linalg.norm(a + t[..., None] * ab - p, axis=2).min(axis=1)
        off[start:start + 256] = d > limit
    return int(np.any(off[back.reshape(-1, 2)], axis=1).sum())


def _free_edge_polylines(path: str):
    """The reference BREP's edges that bound exactly one face, as straight segments
    within 1e-4 mm of the curves (an (n, 2, 3) array), and the shape's loosest tolerance."""
    import numpy as np
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GCPnts import GCPnts_QuasiUniformDeflection
    from OCP.ShapeAnalysis import ShapeAnalysis_ShapeTolerance
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
    from OCP.TopoDS import TopoDS

    from .cad_export import read_cad_file
    from .repair.fuse import ancestors

    shape, _ = read_cad_file(path)
    edge_faces = ancestors(shape, TopAbs_EDGE, TopAbs_FACE)
    out = []
    for i in range(1, edge_faces.Extent() + 1):
        if edge_faces.FindFromIndex(i).Size() != 1:
            continue
        curve = BRepAdaptor_Curve(TopoDS.Edge_s(edge_faces.FindKey(i)))
        sampled = GCPnts_QuasiUniformDeflection(curve, 1e-4)
        pts = np.array([sampled.Value(k).Coord() for k in range(1, sampled.NbPoints() + 1)])
        out.append(np.stack([pts[:-1], pts[1:]], axis=1))
    loosest = ShapeAnalysis_ShapeTolerance().Tolerance(shape, 1)
    return (np.concatenate(out) if out else np.zeros((0, 2, 3))), loosest


def _reread(reader: str, path, size: float, points, timeout: float) -> dict:
    path = str(Path(path).resolve())
    points = json.dumps([list(map(float, p)) for p in points])
    if reader == "gmsh":
        return _run([sys.executable, "-c", _GMSH, path, repr(size), points, repr(NODE_TOLERANCE)], timeout)
    if reader == "netgen":
        return _run([sys.executable, "-c", _NETGEN, path, repr(size), points, repr(NODE_TOLERANCE)], timeout)
    if reader == "ocp":
        root = str(Path(__file__).resolve().parents[1])
        code = f"PATH = {path!r}\nSHIPCAD_ROOT = {root!r}\n" + _OCP
        return _run([sys.executable, "-c", code], timeout)
    if reader == "freecad":
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            script = Path(tmp) / "reread.py"
            script.write_text(f"PATH = {path!r}\n" + _FREECAD)
            return _run(["freecadcmd", str(script)], timeout, cwd=tmp)
    raise ValueError(f"unknown reader {reader!r} (one of {', '.join(READERS)})")
