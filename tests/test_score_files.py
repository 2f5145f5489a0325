"""`shipcad score` on the files of a real run and on hostile mesh files (issue 7, item 13)."""
from __future__ import annotations

import base64
import json
import subprocess
import sys
import time
import tracemalloc
import zlib
from pathlib import Path

import meshio
import numpy as np
import pytest

from conftest import FIXTURES
from metrics import MeshReadError, score_file
from shipcad.cli import main

FORMATS = ("msh", "vtu", "bdf", "inp")


@pytest.fixture(scope="module")
def deck_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("deck") / "run"
    code = main(["run", str(FIXTURES / "deck_panel.json"), "-o", str(out), "-q"])
    assert code in (0, 3)
    return out


def _score_json(capsys, path) -> dict:
    capsys.readouterr()
    assert main(["score", str(path), "--json"]) == 0, capsys.readouterr().err
    return json.loads(capsys.readouterr().out)


def _numbering_free(score: dict) -> dict:
    """The figures of a score, without what names nodes by their index in the file
    (each format numbers them its own way) and without what the file holds beside
    the mesh (cell types as read, imprint-line markers, group labels)."""
    conformity = {k: v for k, v in score["conformity"].items() if not isinstance(v, list)}
    return {"n_nodes": score["n_nodes"], "n_beams": score["n_beams"], "quality": score["quality"],
            "conformity": conformity}


def test_all_four_formats_of_one_mesh_score_the_same(deck_run, capsys):
    scores = {fmt: _score_json(capsys, deck_run / f"mesh.{fmt}") for fmt in FORMATS}
    figures = {fmt: _numbering_free(s) for fmt, s in scores.items()}
    assert figures["msh"] == figures["bdf"] == figures["inp"] == figures["vtu"], {
        fmt: {k: v for k, v in f["quality"].items() if v != figures["bdf"]["quality"][k]} for fmt, f in figures.items()
    }
    deck = (deck_run / "mesh.bdf").read_text().splitlines()
    n_cbar = sum(line.startswith("CBAR") for line in deck)
    n_plotel = sum(line.startswith("PLOTEL") for line in deck)
    assert n_cbar > 0 and n_plotel > 0  # the fixture has rods and an imprint line
    assert scores["bdf"]["n_beams"] == n_cbar
    quality = scores["bdf"]["quality"]
    assert quality["n_quads"] == sum(line.startswith("CQUAD4") for line in deck)
    assert quality["n_trias"] == sum(line.startswith("CTRIA3") for line in deck)
    # the imprint-line edges that msh and vtu hold as line cells are counted apart
    assert scores["msh"]["n_marker_edges"] == scores["vtu"]["n_marker_edges"] == n_plotel


def test_the_text_summary_is_the_same_on_all_four_formats(deck_run, capsys):
    texts = []
    for fmt in FORMATS:
        capsys.readouterr()
        assert main(["score", str(deck_run / f"mesh.{fmt}")]) == 0
        texts.append([line for line in capsys.readouterr().out.splitlines()
                      if not line.startswith(("file", "groups"))])
    assert texts[0] == texts[1] == texts[2] == texts[3]


# ------------------------------------------------------------------ non-finite coordinates
def _one_error_line(err: str, *expected: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert "Warning" not in err and "Traceback" not in err, err
    for text in expected:
        assert text in err, (text, err)


def test_nan_coordinates_in_a_mesh_give_one_line_and_no_numpy_warning(deck_run, tmp_path):
    text = (deck_run / "mesh.inp").read_text().splitlines()
    first = text.index("*NODE, NSET=NALL") + 1
    fields = text[first + 4].split(", ")
    text[first + 4] = ", ".join([fields[0], fields[1], "nan", fields[3]])
    bad = tmp_path / "nan.inp"
    bad.write_text("\n".join(text) + "\n")
    result = subprocess.run([sys.executable, "-m", "shipcad", "score", str(bad)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result
    _one_error_line(result.stderr, str(bad), "node #5", "y = nan")
    assert result.stdout == ""


@pytest.mark.parametrize("value", [np.nan, np.inf], ids=["nan", "inf"])
def test_non_finite_coordinates_in_a_vtu(tmp_path, capsys, value):
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], float)
    points[4, 2] = value
    path = tmp_path / "bad.vtu"
    meshio.write(path, meshio.Mesh(points, [("quad", np.array([[0, 1, 2, 3], [1, 4, 5, 2]]))]))
    assert main(["score", str(path)]) == 2
    _one_error_line(capsys.readouterr().err, str(path), "node #5", f"z = {value!r}")


# ------------------------------------------------------------------ zlib bombs
def _tiny_vtu(path) -> None:
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    meshio.write(path, meshio.Mesh(points, [("quad", np.array([[0, 1, 2, 3]]))]), compression="zlib")


def _zeros_compressed(num_bytes: int) -> bytes:
    packer = zlib.compressobj(9)
    parts = [packer.compress(bytes(min(2**20, num_bytes - k))) for k in range(0, num_bytes, 2**20)]
    return b"".join(parts) + packer.flush()


def _plant_points(path, num_blocks: int, block_size: int, block: bytes) -> None:
    """Replace the points array of a zlib-compressed VTU by `num_blocks` copies of a
    compressed `block`, declared (VTK's header) as blocks of `block_size` bytes."""
    header = np.array([num_blocks, block_size, 0] + [len(block)] * num_blocks, "<u4").tobytes()
    data = (base64.b64encode(header) + base64.b64encode(block * num_blocks)).decode()
    text = Path(path).read_text()
    start = text.index(">", text.index("<DataArray", text.index("<Points"))) + 1
    end = text.index("</DataArray>", start)
    Path(path).write_text(text[:start] + "\n" + data + "\n" + text[end:])


def test_a_zlib_bomb_vtu_is_refused_before_inflating(tmp_path):
    # 600 blocks of 1 MiB of zeros in a 0.8 MB file: meshio took 1.3 GB and 3.4 s
    path = tmp_path / "bomb.vtu"
    _tiny_vtu(path)
    _plant_points(path, 600, 2**20, _zeros_compressed(2**20))
    assert path.stat().st_size < 1_000_000
    start = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "shipcad", "score", str(path), "--json"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2, result
    _one_error_line(result.stderr, str(path), "Points", "629,145,600 bytes", "limit")
    assert result.stdout == ""
    assert time.perf_counter() - start < 20


def test_a_vtu_block_inflating_beyond_its_declared_size_is_refused_in_bounded_memory(tmp_path, capsys):
    # one block declared as 96 bytes that inflates to 256 MiB: meshio took 560 MB
    path = tmp_path / "liar.vtu"
    _tiny_vtu(path)
    _plant_points(path, 1, 96, _zeros_compressed(256 * 2**20))
    tracemalloc.start()
    try:
        code = main(["score", str(path)])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2
    _one_error_line(capsys.readouterr().err, str(path), "Points", "inflates beyond its declared 96 bytes")
    assert peak < 32 * 2**20, peak


@pytest.mark.parametrize("compression", ["zlib", "lzma"])
def test_compressed_vtu_within_the_limit_scores_and_the_limit_is_a_parameter(deck_run, tmp_path, compression):
    mesh = meshio.read(deck_run / "mesh.vtu")
    path = tmp_path / f"{compression}.vtu"
    meshio.write(path, mesh, compression=compression)
    assert score_file(path)["quality"] == score_file(deck_run / "mesh.vtu")["quality"]
    with pytest.raises(MeshReadError, match="more than the limit of 1,000"):
        score_file(path, max_inflated_bytes=1000)


def test_our_msh_reader_reads_what_meshio_reads_and_scores_the_same(deck_run, tmp_path):
    from metrics import msh_reader, score_mesh

    path = deck_run / "mesh.msh"
    ours, theirs = msh_reader.read(path), meshio.read(path)
    assert ours is not None and np.array_equal(ours.points, theirs.points)
    assert [(c.type, c.data.tolist()) for c in ours.cells] == [(c.type, c.data.tolist()) for c in theirs.cells]
    for key in ("gmsh:physical", "gmsh:geometrical"):
        assert [a.tolist() for a in ours.cell_data[key]] == [a.tolist() for a in theirs.cell_data[key]]
    assert {k: v.tolist() for k, v in ours.field_data.items()} == {k: v.tolist() for k, v in theirs.field_data.items()}
    assert score_file(path)["quality"] == score_mesh(theirs)["quality"]
    # what it does not read goes to meshio: another version, binary, a truncated file
    meshio.write(tmp_path / "v22.msh", theirs, file_format="gmsh22")
    assert msh_reader.read(tmp_path / "v22.msh") is None
    assert score_file(tmp_path / "v22.msh")["quality"]["n_elements"] == score_file(path)["quality"]["n_elements"]
    text = path.read_text()
    (tmp_path / "cut.msh").write_text(text[: len(text) // 2])
    assert msh_reader.read(tmp_path / "cut.msh") is None
