"""geometry.step written straight from the shape (`exchange_step_writer`) is, byte for
byte, the file OCCT's STEP writer writes from the same shape: on the fixtures (warped
plates among them), a model with a pillar standing free of the plating (loose edges),
and the shared G1, G2 and W1. Its reals are spelt as OCCT's writer spells them, checked
against a file OCCT wrote."""
from __future__ import annotations

import math
import random
import re

import pytest

from conftest import FIXTURES, REFERENCE, square_panel
from shipcad.api import load, repair
from shipcad.cad_export import prepare_step


def _repaired(source):
    from shipcad.readers.native import from_dict

    model = from_dict(source) if isinstance(source, dict) else load(source)[0]
    return repair(model)


def _with_a_free_pillar() -> dict:
    doc = square_panel()
    doc["points"] += [{"id": 11, "xyz": [1500, 800, 0]}, {"id": 12, "xyz": [1500, 800, 600]}]
    doc["rods"] = doc["rods"] + [{"id": 2, "points": [11, 12], "kind": "pillar"}]
    return doc


def _both_ways(repaired, tmp_path):
    """The file written by `exchange_step_writer` and by OCCT's writer, and whether the
    first route was taken."""
    own = prepare_step(repaired.shape, repaired.manifest, repaired.manifest.tolerance)
    used_own = own.layout is not None and own.doc is None
    (tmp_path / "own").mkdir()
    (tmp_path / "occt").mkdir()
    own_faces = own.write(tmp_path / "own" / "geometry.step")
    occt = prepare_step(repaired.shape, repaired.manifest, repaired.manifest.tolerance, own_writer=False)
    assert occt.layout is None and occt.doc is not None
    assert own_faces == occt.write(tmp_path / "occt" / "geometry.step")
    return ((tmp_path / "own" / "geometry.step").read_bytes(), (tmp_path / "occt" / "geometry.step").read_bytes(),
            used_own)


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom_dirty", "grid_4x4", "warped_patch_dirty", "free_pillar",
                                  "G1", "G2", "W1"])
def test_the_shapes_own_text_is_occts_file_byte_for_byte(name, tmp_path):
    if name == "free_pillar":
        source = _with_a_free_pillar()
    elif name in ("G1", "G2", "W1"):
        source = REFERENCE / f"{name}.json"
        if not source.exists():
            pytest.skip(f"../shared/reference/{name}.json is not here")
    else:
        source = FIXTURES / f"{name}.json"
    own, occt, used_own = _both_ways(_repaired(source), tmp_path)
    assert used_own
    assert own == occt
    text = own.decode("ascii")
    assert text.count("= ADVANCED_FACE(") > 0
    if name in ("free_pillar", "G1"):  # rods off the plating: loose edges, as OCCT writes them
        assert "= GEOMETRIC_CURVE_SET(" in text and "= TRIMMED_CURVE(" in text
    if name not in ("free_pillar", "warped_patch_dirty"):
        assert "= CIRCLE(" in text  # the openings
    if name in ("warped_patch_dirty", "W1"):  # the warped plates' Bezier faces
        assert "= B_SPLINE_SURFACE_WITH_KNOTS(" in text and "= B_SPLINE_CURVE_WITH_KNOTS(" in text


def test_a_rational_surface_is_left_to_occts_writer():
    from OCP.BRep import BRep_Builder
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace
    from OCP.Geom import Geom_BezierSurface
    from OCP.gp import gp_Pnt
    from OCP.TColgp import TColgp_Array2OfPnt
    from OCP.TColStd import TColStd_Array2OfReal
    from OCP.TopoDS import TopoDS_Compound

    from shipcad.exchange_shells import connected_shells
    from shipcad.exchange_step_writer import Unsupported, check_supported

    poles, weights = TColgp_Array2OfPnt(1, 2, 1, 2), TColStd_Array2OfReal(1, 2, 1, 2)
    for i, j, z, w in ((1, 1, 0, 1), (1, 2, 0, 2), (2, 1, 0, 1), (2, 2, 50, 1)):
        poles.SetValue(i, j, gp_Pnt(1000 * (i - 1), 1000 * (j - 1), z))
        weights.SetValue(i, j, w)
    compound, builder = TopoDS_Compound(), BRep_Builder()
    builder.MakeCompound(compound)
    builder.Add(compound, BRepBuilderAPI_MakeFace(Geom_BezierSurface(poles, weights), 1e-6).Face())
    with pytest.raises(Unsupported, match="Geom_BSplineSurface surface"):
        check_supported(connected_shells(compound))


def test_reals_are_spelt_as_occts_writer_spells_them(tmp_path):
    """Points at chosen and random coordinates written by OCCT's STEP writer, read off
    its text, against `step_real`."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeVertex
    from OCP.gp import gp_Pnt
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer
    from OCP.TopoDS import TopoDS_Compound

    from shipcad.exchange_step_writer import step_real

    rng = random.Random(7)
    values = [0.0, -0.0, 0.1, -0.1, 0.09999999999999999, 999.9999999999999, 1000.0, -1000.0, 1.5, 2000.0,
              1e-5, 123.45678901234567, -308.3333333333333, 20040.000000375, 2924.999999533, 1e100, -2.5e-100,
              math.pi, 8163.75, 99.99999999999999, 100.0]
    values += [rng.uniform(-1, 1) * 10 ** rng.randint(-6, 6) for _ in range(600)]
    values += [round(rng.uniform(-30000, 30000), rng.randint(0, 9)) for _ in range(300)]
    while len(values) % 3:
        values.append(1.0)
    compound, builder = TopoDS_Compound(), BRep_Builder()
    builder.MakeCompound(compound)
    triples = [values[i:i + 3] for i in range(0, len(values), 3)]
    for x, y, z in triples:
        builder.Add(compound, BRepBuilderAPI_MakeVertex(gp_Pnt(x, y, z)).Vertex())
    writer = STEPControl_Writer()
    writer.Transfer(compound, STEPControl_AsIs)
    writer.Write(str(tmp_path / "points.step"))
    text = (tmp_path / "points.step").read_text()
    written = re.findall(r"CARTESIAN_POINT\('',\(([^)]*)\)\)", text.replace("\n", "").replace(" ", ""))
    spelt = [w.split(",") for w in written]
    expected = [[step_real(v) for v in xyz] for xyz in triples]
    assert spelt[0] == ["0.", "0.", "0."]  # the representation's origin, then the points in order
    assert spelt[1:] == expected
    assert step_real(20040.000000375) == "2.004000000037E+04" and step_real(-0.0) == "-0." and step_real(2000.0) == "2.E+03"


def test_a_curve_met_that_it_does_not_write_hands_the_file_to_occts_writer(tmp_path, monkeypatch):
    """A curve other than a line or circle is found only as the faces are written; the
    text begun is dropped and OCCT's writer writes the same file from the same shape,
    leaving no temporary file behind."""
    from shipcad import exchange_step_writer

    repaired = _repaired(FIXTURES / "double_bottom_dirty.json")
    expected = prepare_step(repaired.shape, repaired.manifest, repaired.manifest.tolerance, own_writer=False)
    (tmp_path / "occt").mkdir()
    expected.write(tmp_path / "occt" / "geometry.step")
    real_curve = exchange_step_writer._Geometry.curve
    met = []

    def no_circles(geometry, curve):
        from OCP.Geom import Geom_Circle

        if isinstance(curve, Geom_Circle):
            met.append(curve)
            raise exchange_step_writer.Unsupported("a circle, for the test")
        return real_curve(geometry, curve)

    monkeypatch.setattr(exchange_step_writer._Geometry, "curve", no_circles)
    step = prepare_step(repaired.shape, repaired.manifest, repaired.manifest.tolerance)
    assert step.layout is not None
    (tmp_path / "own").mkdir()
    step.write(tmp_path / "own" / "geometry.step")
    assert met and step.layout is None and step.doc is None
    assert (tmp_path / "own" / "geometry.step").read_bytes() == (tmp_path / "occt" / "geometry.step").read_bytes()
    assert sorted(p.name for p in (tmp_path / "own").iterdir()) == ["geometry.step"]
