"""Exporters: msh (own MSH 4.1 writer), vtu (meshio), bdf (Nastran), inp (CalculiX)."""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

# The project is not installed in the test environment: import it from the tree.
_ROOT = str(Path(__file__).resolve().parents[1])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

from mesher.export import SUFFIXES, WRITERS, format_for, write
from mesher.export import bdf as bdf_mod, inp as inp_mod, msh as msh_mod
from mesher.export._common import _real, beam_orientations, real, reals, write_real_rows, write_table
from mesher.export.inp import thickness_set_name
from mesher.export.vtu import quad_eta
from mesher.mesh import Group, ShellMesh

# ----------------------------------------------------------------------------- mesh
# An L: a 400 x 400 deck (z = 0) of 4 x 4 cells, one cell split into two trias,
# and a 400 x 200 wall (y = 400) of 4 x 2 quads standing on the deck's far edge,
# sharing its nodes. A rod of 4 beams along the wall's top edge, an imprint line
# across the deck at y = 200, one response point at the wall's top corner.
DECK_T, WALL_T = 10.0, 8.0
N_NODES, N_QUADS, N_TRIAS, N_BEAMS, N_LINE_EDGES = 35, 23, 2, 4, 4
GROUP_NAMES = {"plate:17", "plate:18", "rod:3", "line:5", "point:126"}


def deck(i: int, j: int) -> int:
    return j * 5 + i


def wall(i: int, k: int) -> int:
    return deck(i, 4) if k == 0 else 25 + (k - 1) * 5 + i


def build_mesh() -> ShellMesh:
    nodes = np.zeros((N_NODES, 3))
    for j in range(5):
        for i in range(5):
            nodes[deck(i, j)] = (100.0 * i, 100.0 * j, 0.0)
    for k in (1, 2):
        for i in range(5):
            nodes[wall(i, k)] = (100.0 * i, 400.0, 100.0 * k)
    quads, trias = [], []
    for j in range(4):
        for i in range(4):
            a, b, c, d = deck(i, j), deck(i + 1, j), deck(i + 1, j + 1), deck(i, j + 1)
            if (i, j) == (1, 1):
                trias += [[a, b, c], [a, c, d]]
            else:
                quads.append([a, b, c, d])
    n_deck_quads = len(quads)
    for k in range(2):
        for i in range(4):
            quads.append([wall(i, k), wall(i, k + 1), wall(i + 1, k + 1), wall(i + 1, k)])
    beams = [[wall(i, 2), wall(i + 1, 2)] for i in range(4)]
    groups = [Group("plate", 17, DECK_T), Group("plate", 18, WALL_T), Group("rod", 3)]
    quad_group = [0] * n_deck_quads + [1] * (len(quads) - n_deck_quads)
    return ShellMesh(
        nodes=nodes,
        quads=np.array(quads, dtype=np.int64),
        trias=np.array(trias, dtype=np.int64),
        beams=np.array(beams, dtype=np.int64),
        groups=groups,
        quad_group=np.array(quad_group, dtype=np.int64),
        tria_group=np.zeros(len(trias), dtype=np.int64),
        beam_group=np.full(len(beams), 2, dtype=np.int64),
        point_nodes={126: wall(4, 2)},
        line_edges={5: np.array([[deck(i, 2), deck(i + 1, 2)] for i in range(4)], dtype=np.int64)},
    )


@pytest.fixture
def mesh() -> ShellMesh:
    return build_mesh()


def test_mesh_fixture_is_consistent(mesh):
    assert (len(mesh.nodes), len(mesh.quads), len(mesh.trias), len(mesh.beams)) == (
        N_NODES, N_QUADS, N_TRIAS, N_BEAMS,
    )
    assert len(np.unique(np.concatenate([mesh.quads.ravel(), mesh.trias.ravel()]))) == N_NODES


# ------------------------------------------------------------------------- registry
def test_registry_and_suffixes(tmp_path, mesh):
    assert set(WRITERS) == {"msh", "vtu", "bdf", "inp"}
    assert format_for("a/b.MSH") == "msh"
    assert format_for("x.nas") == "bdf"
    assert format_for("x.dat", fmt="bdf") == "bdf"
    assert format_for("x.dat", fmt=".inp") == "inp"
    with pytest.raises(ValueError):
        format_for("x.stl")
    with pytest.raises(ValueError):
        format_for("x.msh", fmt="stl")
    for suffix, fmt in SUFFIXES.items():
        out = write(mesh, tmp_path / f"m{suffix}")
        assert out.exists() and out.stat().st_size > 0, fmt
    write(mesh, tmp_path / "deck.dat", fmt="bdf")
    assert (tmp_path / "deck.dat").read_text().rstrip().endswith("ENDDATA")
    # no temporary files left behind
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_unknown_writer_option_is_an_error(tmp_path, mesh):
    with pytest.raises(TypeError):
        write(mesh, tmp_path / "m.msh", beam_section=(1.0, 1.0))
    assert not os.listdir(tmp_path)


@pytest.mark.parametrize("fmt", ["msh", "vtu", "bdf", "inp"])
def test_output_is_deterministic(tmp_path, fmt):
    a = write(build_mesh(), tmp_path / f"a.{fmt}")
    b = write(build_mesh(), tmp_path / f"b.{fmt}")
    first = a.read_bytes()
    assert first == b.read_bytes()
    write(build_mesh(), a)  # rewriting in place gives the same bytes
    assert a.read_bytes() == first


@pytest.mark.parametrize("fmt", ["msh", "bdf", "inp"])
def test_write_is_atomic_on_error(tmp_path, mesh, monkeypatch, fmt):
    target = tmp_path / f"model.{fmt}"
    target.write_text("old content\n")
    module = {"msh": msh_mod, "bdf": bdf_mod, "inp": inp_mod}[fmt]
    calls = {"n": 0}

    def failing_real(x, width=None):
        calls["n"] += 1
        if calls["n"] > 20:
            raise RuntimeError("disk on fire")
        return real(x, width)

    def failing_table(write_, columns, row_format):  # the tables are written a block at a time
        if calls["n"] > 0:
            raise RuntimeError("disk on fire")
        calls["n"] += 21
        write_table(write_, columns, row_format)

    monkeypatch.setattr(module, "real", failing_real)
    monkeypatch.setattr(module, "write_table", failing_table)
    if fmt == "inp":
        monkeypatch.setattr(module, "_r", lambda x: failing_real(x, 20))
    with pytest.raises(RuntimeError):
        write(mesh, target)
    assert target.read_text() == "old content\n"
    assert sorted(os.listdir(tmp_path)) == [target.name]


@pytest.mark.parametrize("through_meshio", [False, True])
def test_vtu_write_is_atomic_on_error(tmp_path, mesh, monkeypatch, through_meshio):
    from mesher.export import vtu

    def boom(out, *args, **kwargs):
        if through_meshio:
            with open(out, "w") as fh:
                fh.write("<partial")
        else:
            out.write("<partial")
        raise RuntimeError("writer failed")

    monkeypatch.setattr(meshio, "write", boom)
    monkeypatch.setattr(vtu, "_write_xml", boom)
    with pytest.raises(RuntimeError):
        write(mesh, tmp_path / "m.vtu", **({"binary": False} if through_meshio else {}))
    assert not os.listdir(tmp_path)


def test_the_vtu_is_meshios_layout_with_its_blocks_compressed_at_once(tmp_path, mesh, monkeypatch):
    """The writer lays the file out as meshio's own does (the same elements, attributes and
    arrays, but for its comment and the compressed bytes), meshio reads back what meshio's
    writer would have written, VTK's reader reads it (when VTK is installed), and the
    blocks compressed by several threads are the bytes compressed one at a time."""
    import re

    from mesher.export import vtu

    ours = write(mesh, tmp_path / "ours.vtu")
    theirs = tmp_path / "theirs.vtu"
    meshio.write(theirs, vtu.to_meshio(mesh), file_format="vtu", binary=True, compression="zlib")

    def layout(path):
        text = re.sub(r">\n[A-Za-z0-9+/=]+\n<", ">\nDATA\n<", path.read_text())
        return re.sub(r"<!--.*-->", "<!---->", text)

    assert layout(ours) == layout(theirs)
    a, b = meshio.read(ours), meshio.read(theirs)
    np.testing.assert_array_equal(a.points, b.points)
    assert [(c.type, c.data.tolist()) for c in a.cells] == [(c.type, c.data.tolist()) for c in b.cells]
    assert a.cell_data.keys() == b.cell_data.keys() and a.point_data.keys() == b.point_data.keys()
    for key in a.cell_data:
        for x, y in zip(a.cell_data[key], b.cell_data[key]):
            assert x.dtype == y.dtype and np.array_equal(x, y), key
    np.testing.assert_array_equal(a.point_data["point_id"], b.point_data["point_id"])

    monkeypatch.setattr(vtu, "PARALLEL_FROM_BYTES", 0)  # every array by the threads
    monkeypatch.setattr(vtu, "BLOCK_BYTES", 64)  # many blocks even for a small mesh
    threads = write(mesh, tmp_path / "threads.vtu")
    monkeypatch.setattr(vtu, "PARALLEL_FROM_BYTES", 1 << 60)
    serial = write(mesh, tmp_path / "serial.vtu")
    assert threads.read_bytes() == serial.read_bytes()
    np.testing.assert_array_equal(meshio.read(threads).points, mesh.nodes)

    vtk = pytest.importorskip("vtkmodules.vtkIOXML")
    from vtkmodules.util.numpy_support import vtk_to_numpy

    for path in (ours, threads):
        reader = vtk.vtkXMLUnstructuredGridReader()
        reader.SetFileName(str(path))
        reader.Update()
        grid = reader.GetOutput()
        assert reader.GetErrorCode() == 0
        assert grid.GetNumberOfPoints() == len(mesh.nodes)
        assert grid.GetNumberOfCells() == sum(len(c.data) for c in b.cells)
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()), mesh.nodes)
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetCellData().GetArray("element_id")),
                                      np.concatenate(b.cell_data["element_id"]))


def test_invalid_mesh_is_rejected(tmp_path, mesh):
    mesh.quads[0, 0] = 999
    with pytest.raises(ValueError):
        write(mesh, tmp_path / "m.msh")
    m2 = build_mesh()
    m2.groups[0] = Group("plate", 17, None)
    with pytest.raises(ValueError):
        write(m2, tmp_path / "m.bdf")
    assert not os.listdir(tmp_path)


# ------------------------------------------------------------------------ numbers
@pytest.mark.parametrize(
    "x, width, expected",
    [
        (0.0, None, "0.0"),
        (-0.0, None, "0.0"),
        (100.0, None, "100.0"),
        (1e-05, None, "1.0E-5"),
        (3e-300, None, "3.0E-300"),
        (1234567.0, 8, "1234567."),
        (12345678.0, 8, "1.235E+7"),
        (2.5e20, None, "2.5E+20"),
        (206000.0, 8, "206000.0"),
        (7.85e-9, 8, "7.85E-9"),
        (833333.3333333334, 8, "833333.3"),
        (-0.7071067811865476, 8, "-0.70711"),
        (-0.000123456789, 8, "-1.23E-4"),
        (1234.5678901234567, 16, "1234.56789012346"),
    ],
)
def test_real_formatting(x, width, expected):
    s = real(x, width)
    assert s == expected
    assert width is None or len(s) <= width
    assert float(s) == pytest.approx(x, rel=1e-2, abs=0)


def test_real_round_trips_without_width():
    rng = np.random.default_rng(1)
    for x in rng.normal(scale=1e3, size=200).tolist() + [1 / 3, 1e-300, 1.7e308]:
        assert float(real(x)) == x


def _reference_real(x: float, width: int | None) -> str:
    """`real` as first written: a regular expression to normalise, every precision from 17 down."""
    def normalise(s: str) -> str:
        mant, sign, exp = re.match(r"^([^eE]*)(?:[eE]([+-]?)0*(\d+))?$", s).groups()
        if "." in mant and exp is not None:
            mant = mant.rstrip("0")
        if "." not in mant:
            mant += "."
        if mant.endswith("."):
            mant += "0"
        return mant if exp is None else f"{mant}E{sign or '+'}{exp}"

    x = 0.0 if x == 0.0 else float(x)
    s = normalise(repr(x))
    if width is None or len(s) <= width:
        return s
    for p in range(17, 0, -1):
        cands = [normalise(f"{x:.{p}g}"), normalise(f"{x:.{max(p - 1, 0)}e}")]
        cands += [c[:-1] for c in cands if c.endswith(".0")]
        fits = [c for c in cands if len(c) <= width]
        if fits:
            return min(fits, key=len)
    raise ValueError(x)


def test_real_skips_precisions_that_cannot_fit_without_changing_a_character():
    rng = np.random.default_rng(7)
    values = (rng.uniform(-1, 1, 1500) * 10.0 ** rng.uniform(-12, 22, 1500)).tolist()
    values += (rng.integers(-10**9, 10**9, 1500) / 10.0 ** rng.integers(0, 18, 1500)).tolist()
    values += [float(f"{m}e{k}") for m in ("9.99999999999999", "9.9999999999999995", "0.99999999999",
                                          "99999.99999999999", "4999.99999999995", "9.5", "99999999.5")
               for k in range(-22, 22)]
    values += [10.0 ** k for k in range(-30, 30)] + [-(10.0 ** k) for k in range(-30, 30)] + [5e-324, 1.7e308]
    def outcome(write, x, width):
        try:
            return write(x, width)
        except ValueError:
            return "does not fit"

    for width in (6, 8, 12, 16, 20, None):
        for x in values:
            assert outcome(real, x, width) == outcome(_reference_real, x, width), (x, width)


# ---------------------------------------------------------------------------- msh
def test_msh_read_back_by_meshio(tmp_path, mesh):
    path = write(mesh, tmp_path / "m.msh")
    text = path.read_text()
    assert text.startswith("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n")
    m = meshio.read(path)
    assert len(m.points) == N_NODES
    counts = {}
    for block in m.cells:
        counts[block.type] = counts.get(block.type, 0) + len(block.data)
    assert counts == {"quad": N_QUADS, "triangle": N_TRIAS, "line": N_BEAMS + N_LINE_EDGES, "vertex": 1}
    assert set(m.field_data) == GROUP_NAMES
    assert {k: int(v[1]) for k, v in m.field_data.items()} == {
        "plate:17": 2, "plate:18": 2, "rod:3": 1, "line:5": 1, "point:126": 0,
    }
    # Same coordinates (meshio keeps nodes in file order: map back by node tag).
    ours = {tuple(p) for p in mesh.nodes.tolist()}
    assert {tuple(p) for p in m.points.tolist()} == ours
    # Same connectivity, up to the node order meshio chose.
    quads_back = {tuple(sorted(map(tuple, m.points[q].tolist()))) for b in m.cells if b.type == "quad" for q in b.data}
    quads_in = {tuple(sorted(map(tuple, mesh.nodes[q].tolist()))) for q in mesh.quads}
    assert quads_back == quads_in


def test_msh_nodes_listed_once_and_element_tags(tmp_path, mesh):
    lines = write(mesh, tmp_path / "m.msh").read_text().splitlines()
    i = lines.index("$Nodes")
    n_blocks, n_nodes, lo, hi = map(int, lines[i + 1].split())
    assert (n_nodes, lo, hi) == (N_NODES, 1, N_NODES)
    tags, k = [], i + 2
    for _ in range(n_blocks):
        dim, ent, param, count = map(int, lines[k].split())
        tags += [int(t) for t in lines[k + 1 : k + 1 + count]]
        k += 1 + 2 * count
    assert lines[k] == "$EndNodes"
    assert sorted(tags) == list(range(1, N_NODES + 1))
    i = lines.index("$Elements")
    n_blocks, n_el, lo, hi = map(int, lines[i + 1].split())
    total = N_QUADS + N_TRIAS + N_BEAMS + N_LINE_EDGES + 1
    assert (n_el, lo, hi) == (total, 1, total)
    k, by_type = i + 2, {}
    for _ in range(n_blocks):
        dim, ent, typ, count = map(int, lines[k].split())
        by_type.setdefault(typ, []).extend(int(r.split()[0]) for r in lines[k + 1 : k + 1 + count])
        k += 1 + count
    assert lines[k] == "$EndElements"
    nq, nt, nb = N_QUADS, N_TRIAS, N_BEAMS
    assert sorted(by_type[3]) == list(range(1, nq + 1))
    assert sorted(by_type[2]) == list(range(nq + 1, nq + nt + 1))
    assert sorted(by_type[1]) == list(range(nq + nt + 1, nq + nt + nb + N_LINE_EDGES + 1))
    assert by_type[15] == [total]


def test_msh_without_line_edges_has_no_line_group(tmp_path, mesh):
    mesh.line_edges = {}
    m = meshio.read(write(mesh, tmp_path / "m.msh"))
    assert set(m.field_data) == GROUP_NAMES - {"line:5"}


def test_msh_with_free_nodes(tmp_path, mesh):
    """A response point on a node no element uses, a node nobody uses and a tiny
    coordinate: every node is still listed exactly once and read back."""
    gmsh = pytest.importorskip("gmsh")
    extra = np.array([[1e-7, -3.3333333333333335, 12345678.9], [5.0, 5.0, 5.0]])
    mesh.nodes = np.vstack([mesh.nodes, extra])
    mesh.point_nodes[7] = N_NODES + 1
    path = write(mesh, tmp_path / "m.msh")
    m = meshio.read(path)
    assert len(m.points) == N_NODES + 2
    assert {tuple(p) for p in m.points.tolist()} == {tuple(p) for p in mesh.nodes.tolist()}
    assert "point:7" in m.field_data
    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        tags, coords, _ = gmsh.model.mesh.getNodes()
        assert sorted(tags.tolist()) == list(range(1, N_NODES + 3))
        xyz = dict(zip(tags.tolist(), coords.reshape(-1, 3).tolist()))
        assert xyz[N_NODES + 1] == extra[0].tolist()
    finally:
        gmsh.finalize()


def test_msh_opened_by_gmsh(tmp_path, mesh):
    gmsh = pytest.importorskip("gmsh")
    path = write(mesh, tmp_path / "m.msh")
    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        groups = gmsh.model.getPhysicalGroups()
        names = {gmsh.model.getPhysicalName(d, t): d for d, t in groups}
        assert names == {"plate:17": 2, "plate:18": 2, "rod:3": 1, "line:5": 1, "point:126": 0}
        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        assert len(node_tags) == N_NODES
        xyz = dict(zip(node_tags.tolist(), coords.reshape(-1, 3).tolist()))
        for i, p in enumerate(mesh.nodes.tolist()):
            assert xyz[i + 1] == p
        types, tags, _ = gmsh.model.mesh.getElements()
        counts = {int(t): len(tg) for t, tg in zip(types, tags)}
        assert counts == {3: N_QUADS, 2: N_TRIAS, 1: N_BEAMS + N_LINE_EDGES, 15: 1}
        d, t = next((d, t) for d, t in groups if gmsh.model.getPhysicalName(d, t) == "point:126")
        (ent,) = gmsh.model.getEntitiesForPhysicalGroup(d, t)
        _, ptags, _ = gmsh.model.mesh.getElements(0, int(ent))
        _, enodes = gmsh.model.mesh.getElementsByType(15, int(ent))
        assert enodes.tolist() == [mesh.point_nodes[126] + 1]
    finally:
        gmsh.finalize()


# ---------------------------------------------------------------------------- vtu
def test_vtu_read_back(tmp_path, mesh):
    m = meshio.read(write(mesh, tmp_path / "m.vtu"))
    assert len(m.points) == N_NODES
    np.testing.assert_array_equal(m.points, mesh.nodes)
    # (meshio's reader joins the beams' and the line edges' blocks)
    assert [b.type for b in m.cells] == ["quad", "triangle", "line"]
    assert [len(b.data) for b in m.cells] == [N_QUADS, N_TRIAS, N_BEAMS + N_LINE_EDGES]
    np.testing.assert_array_equal(m.cells[0].data, mesh.quads)
    cd = {k: np.concatenate(v) for k, v in m.cell_data.items()}
    assert set(cd) == {"element_id", "source_id", "kind", "eta", "thickness", "material", "aspect_ratio",
                       "min_angle", "max_angle", "warp", "violations"}  # the quality fields: test_vtu_fields.py
    total = N_QUADS + N_TRIAS + N_BEAMS + N_LINE_EDGES
    np.testing.assert_array_equal(cd["element_id"], np.arange(1, total + 1))
    q, t, b = N_QUADS, N_QUADS + N_TRIAS, N_QUADS + N_TRIAS + N_BEAMS
    assert cd["source_id"][:q].tolist() == [17] * 15 + [18] * 8
    assert cd["source_id"][q:t].tolist() == [17, 17]
    assert cd["source_id"][t:b].tolist() == [3] * 4
    assert cd["source_id"][b:].tolist() == [5] * 4
    assert cd["kind"].tolist() == [0] * t + [1] * N_BEAMS + [2] * N_LINE_EDGES
    np.testing.assert_allclose(cd["eta"][:q], 1.0)
    assert cd["eta"][q:].tolist() == [-1.0] * (total - q)
    assert cd["thickness"].tolist() == [DECK_T] * 15 + [WALL_T] * 8 + [DECK_T] * 2 + [0.0] * 8
    pid = m.point_data["point_id"]
    assert pid[mesh.point_nodes[126]] == 126 and (pid == -1).sum() == N_NODES - 1


def test_quad_eta():
    nodes = np.array(
        [
            [0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0],  # rectangle: 1
            [0, 0, 0], [1, 0, 0], [1.5, 1, 0], [0.5, 1, 0],  # parallelogram
            [0, 0, 0], [2, 0, 0], [0, 1, 0], [2, 1, 0],  # bow-tie: folded
            [0, 0, 0], [2, 0, 0], [0.5, 0.5, 0], [0, 2, 0],  # non-convex (dart): folded
            [0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0],  # degenerate: folded
        ],
        dtype=float,
    )
    quads = np.arange(20).reshape(5, 4)
    eta = quad_eta(nodes, quads)
    skew = math.atan2(1.0, 0.5)  # parallelogram corner angle at node 0
    assert eta[0] == pytest.approx(1.0)
    assert eta[1] == pytest.approx(1 - (2 / math.pi) * abs(math.pi / 2 - skew))
    assert eta[2:].tolist() == [0.0, 0.0, 0.0]
    # orientation does not matter
    assert quad_eta(nodes, quads[:, ::-1]).tolist() == pytest.approx(eta.tolist())


# ---------------------------------------------------------------------------- bdf
def _bdf_cards(text: str) -> dict[str, list[str]]:
    cards: dict[str, list[str]] = {}
    for line in text.splitlines():
        if not line or line.startswith("$") or line.startswith("*"):
            continue
        name = line[:8].strip()
        cards.setdefault(name, []).append(line)
    return cards


def _fields(line: str) -> list[str]:
    return [line[k : k + 8].strip() for k in range(0, len(line), 8)]


def test_bdf_deck(tmp_path, mesh):
    text = write(mesh, tmp_path / "m.bdf").read_text()
    assert text.startswith("$ Nastran bulk data written by")
    assert "BEGIN BULK" in text and text.endswith("ENDDATA\n")
    assert all(len(line) <= 80 for line in text.splitlines())
    cards = _bdf_cards(text)
    assert len(cards["GRID*"]) == N_NODES
    assert len(cards["CQUAD4"]) + len(cards["CTRIA3"]) == mesh.n_shells
    assert len(cards["CQUAD4"]) == N_QUADS and len(cards["CTRIA3"]) == N_TRIAS
    assert len(cards["CBAR"]) == N_BEAMS
    assert len(cards["PLOTEL"]) == N_LINE_EDGES
    assert len(cards["MAT1"]) == 1 and len(cards["PBARL"]) == 1
    pshell = {int(_fields(c)[1]): float(_fields(c)[3]) for c in cards["PSHELL"]}
    assert pshell == {1: WALL_T, 2: DECK_T}  # ascending thickness
    assert all(_fields(c)[2] == "1" and _fields(c)[4] == "1" for c in cards["PSHELL"])
    mat = _fields(cards["MAT1"][0])
    assert float(mat[2]) == 206000.0 and float(mat[4]) == 0.3 and float(mat[5].replace("E", "e")) == 7.85e-9
    # the default rod section: a 100 x 10 flat bar (DIM1 = thickness along z, DIM2 = height along y)
    lines = text.splitlines()
    at = next(k for k, line in enumerate(lines) if line.startswith("PBARL"))
    pbarl = _fields(lines[at])
    assert pbarl[1:3] == ["3", "1"] and pbarl[4] == "BAR"
    assert [float(x) for x in _fields(lines[at + 1])[1:4]] == [10.0, 100.0, 0.0]
    assert "A 1000, I1 833333.3, I2 8333.333, I12 0, J 31233.35" in lines[at - 1]
    # element ids unique and in the documented order
    eids = [int(_fields(c)[1]) for k in ("CQUAD4", "CTRIA3", "CBAR", "PLOTEL") for c in cards[k]]
    assert eids == list(range(1, len(eids) + 1))
    # shells get the PID of their thickness; connectivity is 1-based
    quad0 = _fields(cards["CQUAD4"][0])
    assert quad0[2] == "2" and [int(g) - 1 for g in quad0[3:7]] == mesh.quads[0].tolist()
    assert _fields(cards["CQUAD4"][-1])[2] == "1"
    # CBAR orientation vectors are unit and perpendicular to the bars (a hand-made mesh
    # without plate frames: no offsets, so no continuation lines)
    for line, (a, b) in zip(cards["CBAR"], mesh.beams.tolist()):
        f = _fields(line)
        assert f[2] == "3" and (int(f[3]), int(f[4])) == (a + 1, b + 1)
        v = np.array([float(x) for x in f[5:8]])
        d = mesh.nodes[b] - mesh.nodes[a]
        assert abs(v @ d) < 1e-6 * np.linalg.norm(d) and np.linalg.norm(v) == pytest.approx(1.0)
    # GRID* coordinates read back exactly
    lines = text.splitlines()
    for k, line in enumerate(lines):
        if line.startswith("GRID*"):
            nid = int(line[8:24])
            x, y = float(line[40:56]), float(line[56:72])
            z = float(lines[k + 1][8:24])
            assert [x, y, z] == mesh.nodes[nid - 1].tolist()
    assert "$ point:126 = GRID 35" in text


def test_bdf_without_skeleton(tmp_path, mesh):
    text = write(mesh, tmp_path / "m.bdf", skeleton=False).read_text()
    assert "CEND" not in text and "BEGIN BULK" in text


def test_beam_orientation_is_perpendicular():
    rng = np.random.default_rng(3)
    nodes = rng.normal(size=(20, 3))
    nodes[1] = nodes[0] + [0, 0, 5.0]  # along z: not z
    beams = np.array([[0, 1]] + [[2 * k, 2 * k + 1] for k in range(1, 10)])
    m = ShellMesh.empty()
    m.nodes, m.beams = nodes, beams
    v = beam_orientations(m)
    d = nodes[beams[:, 1]] - nodes[beams[:, 0]]
    d /= np.linalg.norm(d, axis=1)[:, None]
    np.testing.assert_allclose(np.einsum("ij,ij->i", v, d), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)
    assert abs(v[0, 2]) < 1e-12
    # a bar along x gets z (the default web direction for a deck stiffener)
    m.nodes = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    m.beams = np.array([[0, 1]])
    assert beam_orientations(m).tolist() == [[0.0, 0.0, 1.0]]


# ---------------------------------------------------------------------------- inp
def _inp_blocks(text: str) -> list[tuple[str, list[str]]]:
    blocks: list[tuple[str, list[str]]] = []
    for line in text.splitlines():
        if line.startswith("**"):
            continue
        if line.startswith("*"):
            blocks.append((line, []))
        else:
            blocks[-1][1].append(line)
    return blocks


def test_inp_model(tmp_path, mesh):
    text = write(mesh, tmp_path / "m.inp").read_text()
    assert not [line for line in text.upper().splitlines() if line.startswith("*STEP")]
    for line in text.splitlines():
        assert len(line) < 256
        if not line.startswith("*"):
            assert len(line.split(",")) <= 16
    blocks = _inp_blocks(text)
    keys = [k for k, _ in blocks]
    assert keys[0] == "*HEADING"
    elements = {k: d for k, d in blocks if k.startswith("*ELEMENT")}
    assert {k: len(d) for k, d in elements.items()} == {
        "*ELEMENT, TYPE=S4": N_QUADS, "*ELEMENT, TYPE=S3": N_TRIAS, "*ELEMENT, TYPE=B31": N_BEAMS,
    }
    assert len(dict(blocks)["*NODE, NSET=NALL"]) == N_NODES

    def ids(data):
        return [int(x) for line in data for x in line.split(",")]

    elsets = {k.split("=")[1]: ids(d) for k, d in blocks if k.startswith("*ELSET")}
    assert set(elsets) == {"PLATE_17", "PLATE_18", "ROD_3", "SHELL_T8", "SHELL_T10", "MAT_STEEL"}
    assert elsets["MAT_STEEL"] == list(range(1, 30))
    assert elsets["PLATE_17"] == list(range(1, 16)) + [24, 25]
    assert elsets["PLATE_18"] == list(range(16, 24))
    assert elsets["ROD_3"] == [26, 27, 28, 29]
    assert sorted(elsets["SHELL_T8"] + elsets["SHELL_T10"]) == list(range(1, 26))
    nsets = {k.split("=")[1]: ids(d) for k, d in blocks if k.startswith("*NSET")}
    assert nsets == {"POINT_126": [35], "LINE_5": [11, 12, 13, 14, 15], "ROD_3_NODES": [31, 32, 33, 34, 35]}
    surfaces = {k: d for k, d in blocks if k.startswith("*SURFACE")}
    assert surfaces == {"*SURFACE, NAME=SURF_PLATE_17, TYPE=ELEMENT": ["PLATE_17, SPOS"],
                        "*SURFACE, NAME=SURF_PLATE_18, TYPE=ELEMENT": ["PLATE_18, SPOS"]}
    shell = {k: d for k, d in blocks if k.startswith("*SHELL SECTION")}
    assert shell == {
        "*SHELL SECTION, ELSET=SHELL_T8, MATERIAL=STEEL": ["8.0"],
        "*SHELL SECTION, ELSET=SHELL_T10, MATERIAL=STEEL": ["10.0"],
    }
    beam = [(k, d) for k, d in blocks if k.startswith("*BEAM SECTION")]
    assert beam == [("*BEAM SECTION, ELSET=ROD_3, MATERIAL=STEEL, SECTION=RECT", ["100.0, 10.0", "0.0, 0.0, 1.0"])]
    mat = dict(blocks)
    assert mat["*ELASTIC"] == ["206000.0, 0.3"] and mat["*DENSITY"] == ["7.85E-9"]


def test_inp_curved_rod_gets_one_section_per_orientation(tmp_path, mesh):
    # Bend the rod: its last two beams run along y instead of x.
    m = mesh
    extra = np.array([[400.0, 500.0, 200.0], [400.0, 600.0, 200.0]])
    m.nodes = np.vstack([m.nodes, extra])
    m.beams = np.vstack([m.beams[:2], [[wall(2, 2), 35], [35, 36]]])
    text = write(m, tmp_path / "m.inp").read_text()
    blocks = _inp_blocks(text)
    beam = {k.split(",")[1].split("=")[1]: d for k, d in blocks if k.startswith("*BEAM SECTION")}
    assert set(beam) == {"ROD_3_N1", "ROD_3_N2"} or set(beam) == {"ROD_3"}
    elsets = {k.split("=")[1] for k, _ in blocks if k.startswith("*ELSET")}
    assert "ROD_3" in elsets
    # every beam is in exactly one section, with a perpendicular n1
    covered = []
    for name, (_, n1) in beam.items():
        members = [int(x) for k, d in blocks if k == f"*ELSET, ELSET={name}" for line in d for x in line.split(",")]
        covered += members
        n = np.array([float(x) for x in n1.split(",")])
        for eid in members:
            a, b = m.beams[eid - 26]
            assert abs(n @ (m.nodes[b] - m.nodes[a])) < 1e-9
    assert sorted(covered) == [26, 27, 28, 29]


def test_thickness_set_names():
    assert thickness_set_name(10.0) == "SHELL_T10"
    assert thickness_set_name(12.5) == "SHELL_T12P5"
    assert re.fullmatch(r"[A-Z][A-Z0-9_]*", thickness_set_name(1e-5))


CCX_STEP = """\
*NSET, NSET=FIXED
{fixed}
*NSET, NSET=LOAD
{load}
*STEP
*STATIC
*BOUNDARY
FIXED, 1, 6
*CLOAD
LOAD, 3, -1000.
*NODE FILE
U
*NODE PRINT, NSET=LOAD
U
*NODE PRINT, NSET=FIXED
U
*END STEP
"""


def _frd_displacements(text: str) -> np.ndarray:
    out, in_disp = [], False
    for line in text.splitlines():
        if line.startswith(" -4") and "DISP" in line:
            in_disp = True
        elif in_disp and line.startswith(" -3"):
            break
        elif in_disp and line.startswith(" -1"):
            out.append([float(line[13 + 12 * k : 25 + 12 * k]) for k in range(3)])
    return np.array(out)


def test_inp_solved_by_calculix(tmp_path, mesh):
    ccx = shutil.which("ccx")
    if ccx is None:
        pytest.skip("CalculiX (ccx) is not installed")
    src = write(mesh, tmp_path / "model.inp")
    fixed = [i + 1 for i, p in enumerate(mesh.nodes.tolist()) if p[0] == 0.0]
    load = deck(4, 0) + 1  # the deck's free corner, far from the clamped edge x = 0
    job = tmp_path / "job.inp"
    job.write_text(src.read_text() + CCX_STEP.format(fixed=", ".join(map(str, fixed)), load=load))
    env = dict(os.environ, OMP_NUM_THREADS="1", CCX_NPROC_EQUATION_SOLVER="1")
    res = subprocess.run(
        [ccx, "-i", "job"], cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env
    )
    log = res.stdout + res.stderr
    assert res.returncode == 0, log[-3000:]
    assert "*ERROR" not in log, log[-3000:]
    # The .frd holds the expanded 3D mesh (CalculiX expands shells and beams).
    u = _frd_displacements((tmp_path / "job.frd").read_text())
    assert len(u) >= N_NODES and np.all(np.isfinite(u))
    assert np.abs(u).max() > 0
    # The .dat holds the printed sets, on the model's own nodes.
    disp = {}
    for line in (tmp_path / "job.dat").read_text().splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[0].isdigit():
            disp[int(parts[0])] = [float(v) for v in parts[1:]]
    assert set(disp) == set(fixed) | {load}
    assert all(max(map(abs, v)) < 1e-12 for n, v in disp.items() if n != load)  # clamped
    assert disp[load][2] < -1e-3  # pushed down, by a visible amount


def test_an_os_error_names_the_file_and_format(tmp_path, mesh):
    from mesher.export import WriteError

    with pytest.raises(WriteError) as info:
        write(mesh, tmp_path / "no-such-folder" / "deck.bdf")
    assert info.value.format == "bdf" and "deck.bdf" in str(info.value) and "cannot write bdf" in str(info.value)


def test_every_writer_module_registers_itself():
    from mesher import export

    for mod in export._MODULES:
        assert export.WRITERS[mod.FORMAT] is mod.write
        assert all(export.SUFFIXES[s] == mod.FORMAT for s in mod.SUFFIXES)


@pytest.mark.parametrize("fmt", ["msh", "bdf", "inp"])
def test_tables_written_in_blocks_give_the_same_text(tmp_path, mesh, monkeypatch, fmt):
    """Large tables are formatted a block of rows at a time (`_common.write_rows`); with
    blocks of 3 rows (a block boundary inside every table) the file is the same bytes."""
    from mesher.export import _common

    whole = tmp_path / f"whole.{fmt}"
    write(mesh, whole)
    monkeypatch.setattr(_common, "ROWS_PER_WRITE", 3)
    blocks = tmp_path / f"blocks.{fmt}"
    write(mesh, blocks)
    assert len(mesh.nodes) > 3 and len(mesh.quads) > 3
    assert blocks.read_bytes() == whole.read_bytes()


def test_the_node_texts_worked_out_once_give_each_file_its_own_bytes(tmp_path, mesh, monkeypatch):
    """Within `numbers_shared`, msh, bdf and inp print the nodes from reprs worked out once
    (the msh file a block of them per entity): the same bytes as each worked out alone, in
    blocks too, for the mesh's own array and for an unpickled copy of it (which the
    writers' `np.asarray(..., dtype=np.float64)` makes a new view of)."""
    import pickle
    from dataclasses import replace

    from mesher.export import _common, numbers_shared

    alone = {fmt: tmp_path / f"alone.{fmt}" for fmt in ("msh", "bdf", "inp")}
    for path in alone.values():
        write(mesh, path)
    unpickled = replace(mesh, nodes=pickle.loads(pickle.dumps(mesh.nodes)))
    worked_out = []
    original = _common._Reprs.texts
    monkeypatch.setattr(_common._Reprs, "texts", lambda self: worked_out.append(1) or original(self))
    for name, which in (("own", mesh), ("unpickled", unpickled)):
        for rows in (None, 3):
            if rows is not None:
                monkeypatch.setattr(_common, "ROWS_PER_WRITE", rows)
            worked_out.clear()
            with numbers_shared(which.nodes):
                for fmt, path in alone.items():
                    shared = tmp_path / f"{name}-{rows}.{fmt}"
                    write(which, shared)
                    assert shared.read_bytes() == path.read_bytes(), (name, rows, fmt)
            assert len(worked_out) >= 3  # every writer took the shared texts (held once, asked by each)
    assert _common._shared.get() is None
    assert _common.shared_reprs(mesh.nodes) is None  # outside: each writer works them out itself
    with numbers_shared(mesh.nodes):
        assert _common.shared_reprs(mesh.nodes[1:]) is None  # other numbers than those held
        assert _common.shared_reprs(mesh.nodes.copy()) is None


@pytest.mark.parametrize("width", [None, 8, 16, 20])
def test_reals_print_every_number_as_real_does(width):
    """The block formatter of the tables gives `_real`'s text for every number: random
    sizes from 1e-8 to 1e18, whole numbers, rounded coordinates, and the edges of its
    fast paths (1e-4, 1e-3, 1e16, -0.0, 15-digit whole numbers)."""
    rng = np.random.default_rng(1)
    values = np.concatenate([
        rng.normal(0, 1, 20000) * 10.0 ** rng.integers(-8, 18, 20000),
        rng.integers(-10**6, 10**6, 3000).astype(float), rng.integers(-10**17, 10**17, 1000).astype(float),
        np.round(rng.normal(0, 1e4, 3000), 3),
        [0.0, -0.0, 1e-4, -1e-4, 9.999e-5, 1e-3, 9.999e-4, 1e16, -1e16, 9999999999999998.0, 1e15,
         123456789012345.0, -12345678901234.0, 0.1, 1 / 3, -1 / 3, 2e5 / 3, 1e-300, 5e-324],
    ])
    assert reals(values, width) == [_real(x, width) for x in values.tolist()]


def test_tables_are_the_rows_as_lines():
    rows = np.array([[1.5, -0.0, 1e-5], [123456.78901234567, 2.0, -3.25]])
    text = []
    write_real_rows(text.append, rows, "%d: %s %s %s\n", width=16, numbers=np.array([7, 8]))
    assert "".join(text) == "".join(f"{n}: {real(a, 16)} {real(b, 16)} {real(c, 16)}\n"
                                    for n, (a, b, c) in zip((7, 8), rows.tolist()))
    text = []
    write_table(text.append, [np.array([1, 2]), np.array([30, 40])], "%8d%8d\n")
    assert "".join(text) == f"{1:>8}{30:>8}\n{2:>8}{40:>8}\n"
