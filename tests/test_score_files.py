"""`shipcad score` on the files of a real run and on hostile mesh files (issue 7, item 13)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import FIXTURES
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
