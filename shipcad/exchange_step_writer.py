"""geometry.step's text written straight from the exchange shape, without OCCT's STEP
transfer.

OCCT's writer (`STEPCAFControl_Writer`) first builds an entity for every point,
direction, curve, edge, loop and face, with a map from every sub-shape to its
entities, and then the whole text of the file in memory before it writes a byte:
the 30 x 30 grid's STEP took 19 s of CPU and 1.15 GB, beside the meshing. Here each
face's records are made and written as the walk meets it. The records are those OCCT
writes for the exchange document (AP214, every face named, no p-curves, the colours
left to `exchange_step_text`), numbered, spelt and wrapped as its `StepData_StepWriter`
does, so that the file is the one OCCT's writer writes, byte for byte; the tests
compare the two.

What the repaired models are made of is written: shells of faces on planes and on
polynomial Bezier or B-spline surfaces (warped plates), bounded by lines, circles and
polynomial Bezier or B-spline curves, and loose straight or circular edges (rods).
Anything else (a rational or closed B-spline, a loose vertex) raises `Unsupported`,
and the caller takes OCCT's writer; `path` is then left as it was."""
from __future__ import annotations

import math
import os
from pathlib import Path

LINE_LIMIT = 72
"""StepData_StepWriter's line length: a token that would pass it starts a new line."""


class Unsupported(Exception):
    """The shape holds something this writer does not write."""


def step_real(value: float) -> str:
    """A real as OCCT's STEP writer spells it (`Interface_FloatWriter` with 12 digits):
    `%14.12f` for magnitudes in [0.1, 1000), else `%14.12E`; then, within the first 16
    characters, the exponent is taken off (and dropped if +00), the mantissa cut at 15
    characters where it is longer (a fixed-point value of 100 or more keeps 11
    decimals, truncated), its trailing zeros dropped (its point kept) and the exponent
    put back."""
    if value == 0.0:
        return "-0." if math.copysign(1.0, value) < 0 else "0."
    text = _SPELT.get(value)
    if text is not None:
        return text
    in_range = 0.1 <= value < 1000.0 or -1000.0 < value <= -0.1
    text = ("%14.12f" if in_range else "%14.12E") % value
    end, exponent = 0, ""
    for i in range(16):
        end = i
        if i >= len(text):
            break
        if text[i] in "eE":
            exponent = "E" + text[i + 1:i + 5]
            if exponent == "E+00":
                exponent = ""
            break
    j = end - 1
    while j > 0 and text[j] == "0":
        j -= 1
    text = text[:j + 1] + exponent
    if len(_SPELT) < SPELT_KEPT:
        _SPELT[value] = text
    return text


_SPELT: dict[float, str] = {}
"""Reals already spelt: a model's coordinates repeat (the 15 x 15 grid's file spells
394,342 reals, 454 distinct). A zero is never looked up here: 0.0 and -0.0 are equal
keys, spelt differently."""
SPELT_KEPT = 1 << 16
"""At most this many reals are kept spelt (a few MB)."""


def step_string(text: str) -> str:
    """A STEP string literal (quotes doubled, backslashes escaped); ASCII only."""
    if not text.isascii():
        raise Unsupported(f"the name {text!r} is not ASCII")
    return "'" + text.replace("\\", "\\\\").replace("'", "''") + "'"


class _Enum(str):
    """An enumeration token: StepData_StepWriter asks room for 2 more characters before it."""


def record(number: int, kind: str, params: list) -> str:
    """`#N = KIND(params);` with its newline, wrapped as StepData_StepWriter wraps it.
    `params`: tokens (str), lists of params, or `(name, [params])` typed values
    (`PARAMETER_VALUE(0.)`)."""
    flat = f"#{number} = {kind}({_joined(params)});"
    if len(flat) <= LINE_LIMIT:
        return flat + "\n"
    return _wrapped(number, kind, params)


def _joined(params: list) -> str:
    parts = []
    for p in params:
        if isinstance(p, str):
            parts.append(p)
        elif isinstance(p, tuple):
            parts.append(f"{p[0]}({_joined(p[1])})")
        else:
            parts.append(f"({_joined(p)})")
    return ",".join(parts)


NEW_LINE = object()
"""In a list of parameters: the writer starts a new line here (StepData_StepWriter::NewLine)."""
JOIN_LAST = object()
"""In a list of parameters: should a later token not fit, the line breaks here instead,
after the token just sent, and what follows goes on the new line
(StepData_StepWriter::JoinLast, Interface_LineBuffer::SetKeep)."""


class _Lines:
    """A record's text as StepData_StepWriter lays it out: a token that would pass
    LINE_LIMIT starts a new line, indented two spaces per parenthesis open (`level`)."""

    def __init__(self, head: str):
        self.lines: list[str] = []
        self.indent, self.text, self.level = 0, head, 0
        self.keep: int | None = None

    def add(self, token: str, more: int = 0) -> None:
        need = len(token) + more
        while self.text and self.indent + len(self.text) + need > LINE_LIMIT:
            keep, self.keep = self.keep, None
            if keep is not None and len(self.text) - keep - 1 + need < LINE_LIMIT:  # what follows it moves down
                self.lines.append(" " * self.indent + self.text[:keep])
                self.text = self.text[keep:]
            else:
                self.lines.append(" " * self.indent + self.text)
                self.text = ""
            self.indent = 2 * self.level
        self.text += token

    def new_line(self) -> None:
        if self.text:
            self.lines.append(" " * self.indent + self.text)
        self.indent, self.text, self.keep = 2 * self.level, "", None

    def send(self, items: list) -> None:
        """Parameters, comma-separated; lists and typed values opened and closed."""
        first = True
        for item in items:
            if item is NEW_LINE:
                self.new_line()
                continue
            if item is JOIN_LAST:
                self.keep = len(self.text)
                continue
            if not first:
                self.add(",")
            first = False
            if isinstance(item, str):
                self.add(item, 2 if isinstance(item, _Enum) else 0)
                continue
            if isinstance(item, tuple):
                self.add(item[0])
                item = item[1]
            self.add("(")
            self.level += 1
            self.send(item)
            self.add(")")
            self.level -= 1

    def start_entity(self, kind: str) -> None:
        """An entity's type and its opening parenthesis; the type's line starts unindented."""
        self.add(kind)
        self.indent, self.level = 0, 0
        self.add("(")
        self.level = 1

    def text_with_newline(self) -> str:
        self.lines.append(" " * self.indent + self.text)
        return "\n".join(self.lines) + "\n"


def _wrapped(number: int, kind: str, params: list) -> str:
    """`record`'s text laid out token by token."""
    lines = _Lines(f"#{number} = ")
    lines.start_entity(kind)
    lines.send(params)
    lines.add(");")
    return lines.text_with_newline()


def complex_record(number: int, parts: list[tuple[str, list]]) -> str:
    """`#N = ( A(...) B(...) );`, a complex entity's record, laid out as OCCT lays it."""
    lines = _Lines(f"#{number} = ")
    lines.add("( ")
    for k, (kind, params) in enumerate(parts):
        if k:
            lines.add(")")
            lines.add(" ")
        lines.start_entity(kind)
        lines.send(params)
    lines.add(") ")
    lines.add(");")
    return lines.text_with_newline()


_TRUE, _FALSE = ".T.", ".F."
_KNOT_SPEC = {"GeomAbs_NonUniform": ".UNSPECIFIED.", "GeomAbs_Uniform": ".UNIFORM_KNOTS.",
              "GeomAbs_QuasiUniform": ".QUASI_UNIFORM_KNOTS.", "GeomAbs_PiecewiseBezier": ".PIECEWISE_BEZIER_KNOTS."}
"""A B-spline's knot distribution as STEP's knot type (a surface's, where its two
directions agree; else unspecified)."""
_STARS = "'',*,*,"


class _Records:
    """The data section's records, numbered as they are made. A record whose text needs
    numbers not yet given (a shell lists its faces) is `reserve`d and `fill`ed later;
    the others are written (`flush`) as soon as the records before them are; the body
    notes where each late one goes, and `write_step_text` puts them there."""

    def __init__(self, body, first: int):
        self.body = body
        self.next = first
        self.done: dict[int, str] = {}
        self.late: dict[int, int] = {}  # number -> offset in the body where it goes
        self.late_text: dict[int, str] = {}
        self.written = first  # the next number to write
        self.offset = 0

    def reserve(self) -> int:
        number = self.next
        self.next += 1
        return number

    def put(self, number: int, kind: str, params: list) -> int:
        self.done[number] = record(number, kind, params)
        return number

    def put_joined(self, number: int, kind: str, joined: str, params: list) -> int:
        """`put`, given the parameters' text on one line too (`_joined(params)`): most
        records fit on a line, and are then written without walking their parameters."""
        flat = f"#{number} = {kind}({joined});"
        self.done[number] = flat + "\n" if len(flat) <= LINE_LIMIT else record(number, kind, params)
        return number

    def later(self, number: int) -> None:
        """`number` is filled only once its references are made (`fill`)."""
        self.late[number] = -1

    def fill(self, number: int, kind: str, params: list) -> None:
        self.late_text[number] = record(number, kind, params)

    def flush(self) -> None:
        chunks = []
        while self.written < self.next:
            n = self.written
            if n in self.late and self.late[n] < 0:
                self.late[n] = self.offset + sum(len(c) for c in chunks)
            else:
                text = self.done.pop(n, None)
                if text is None:
                    break
                chunks.append(text)
            self.written += 1
        if chunks:
            data = "".join(chunks).encode("ascii")
            self.body.write(data)
            self.offset += len(data)


class _Written:
    """The numbers of the records of shapes already written (vertices, edges), a shape
    found whatever its orientation (`IsSame`)."""

    def __init__(self):
        from OCP.TopTools import TopTools_IndexedMapOfShape

        self.shapes = TopTools_IndexedMapOfShape()
        self.numbers: list[int] = []

    def number(self, shape) -> int:
        """Its record's number, 0 if not written."""
        k = self.shapes.FindIndex(shape)
        return self.numbers[k - 1] if k else 0

    def add(self, shape, number: int) -> int:
        self.shapes.Add(shape)
        self.numbers.append(number)
        return number


class _Geometry:
    """The records of points, directions and placements (each its own record, as OCCT
    writes them: nothing but topology is shared)."""

    def __init__(self, records: _Records):
        from OCP import Geom
        from OCP.GeomConvert import GeomConvert

        self.r = records
        self.geom, self.convert = Geom, GeomConvert  # imported once: a function's import costs a lookup a call

    def point(self, p) -> int:
        return self._triple("CARTESIAN_POINT", p.Coord())

    def direction(self, d) -> int:
        return self._triple("DIRECTION", d.Coord())

    def _triple(self, kind: str, coords: tuple[float, float, float]) -> int:
        xyz = [step_real(c) for c in coords]
        return self.r.put_joined(self.r.reserve(), kind, f"'',({xyz[0]},{xyz[1]},{xyz[2]})", ["''", xyz])

    def placement(self, ax, axis=None) -> int:
        """AXIS2_PLACEMENT_3D of a gp_Ax2 or gp_Ax3: location, axis (`axis` if given),
        reference direction."""
        n = self.r.reserve()
        p = self.point(ax.Location())
        z = self.direction(ax.Direction() if axis is None else axis)
        x = self.direction(ax.XDirection())
        return self.r.put_joined(n, "AXIS2_PLACEMENT_3D", f"'',#{p},#{z},#{x}", ["''", f"#{p}", f"#{z}", f"#{x}"])

    def curve(self, curve) -> int:
        """LINE, CIRCLE or B_SPLINE_CURVE_WITH_KNOTS of a 3D curve (a trimmed curve by its
        basis, a Bezier curve as the B-spline it is)."""
        Geom_BezierCurve, Geom_BSplineCurve = self.geom.Geom_BezierCurve, self.geom.Geom_BSplineCurve
        Geom_Circle, Geom_Line, Geom_TrimmedCurve = self.geom.Geom_Circle, self.geom.Geom_Line, self.geom.Geom_TrimmedCurve
        GeomConvert = self.convert
        while isinstance(curve, Geom_TrimmedCurve):
            curve = curve.BasisCurve()
        if isinstance(curve, Geom_Line):
            n = self.r.reserve()
            axis = curve.Position()
            p = self.point(axis.Location())
            v = self.r.reserve()
            d = self.direction(axis.Direction())
            self.r.put_joined(v, "VECTOR", f"'',#{d},1.", ["''", f"#{d}", "1."])
            return self.r.put_joined(n, "LINE", f"'',#{p},#{v}", ["''", f"#{p}", f"#{v}"])
        if isinstance(curve, Geom_Circle):
            # OCCT's writer writes a copy of the edge's curve moved by the edge's location,
            # identity here, and moving a gp_Ax2 sets its axis to X ^ Y: the same direction,
            # but not always the same sign of a zero component
            n = self.r.reserve()
            position = curve.Position()
            a = self.placement(position, position.XDirection().Crossed(position.YDirection()))
            return self.r.put(n, "CIRCLE", ["''", f"#{a}", step_real(curve.Radius())])
        if isinstance(curve, Geom_BezierCurve):
            curve = GeomConvert.CurveToBSplineCurve_s(curve)  # as OCCT's writer writes a Bezier curve
        if isinstance(curve, Geom_BSplineCurve) and not curve.IsRational() and not curve.IsPeriodic() \
                and not curve.IsClosed():
            n = self.r.reserve()
            poles = [f"#{self.point(curve.Pole(i))}" for i in range(1, curve.NbPoles() + 1)]
            knots = range(1, curve.NbKnots() + 1)
            return self.r.put(n, "B_SPLINE_CURVE_WITH_KNOTS", [
                "''", str(curve.Degree()), poles, _Enum(".UNSPECIFIED."), _FALSE, _FALSE,
                [str(curve.Multiplicity(i)) for i in knots], [step_real(curve.Knot(i)) for i in knots],
                _Enum(_KNOT_SPEC[curve.KnotDistribution().name])])
        raise Unsupported(f"a {type(curve).__name__} curve")

    def surface(self, surface) -> int:
        """PLANE, or B_SPLINE_SURFACE_WITH_KNOTS of a polynomial Bezier or B-spline surface."""
        Geom_BezierSurface, Geom_Plane, GeomConvert = self.geom.Geom_BezierSurface, self.geom.Geom_Plane, self.convert
        if isinstance(surface, Geom_Plane):
            n = self.r.reserve()
            a = self.placement(surface.Position())
            return self.r.put_joined(n, "PLANE", f"'',#{a}", ["''", f"#{a}"])
        if isinstance(surface, Geom_BezierSurface):
            surface = GeomConvert.SurfaceToBSplineSurface_s(surface)  # as OCCT's writer writes a Bezier surface
        if not _plain_bspline_surface(surface):
            raise Unsupported(f"a {type(surface).__name__} surface")
        n = self.r.reserve()
        rows = []
        for i in range(1, surface.NbUPoles() + 1):  # a line per row of poles, as OCCT writes them
            rows.append(NEW_LINE)
            row = []
            for j in range(1, surface.NbVPoles() + 1):
                row += [f"#{self.point(surface.Pole(i, j))}", JOIN_LAST]
            rows.append(row)
        u, v = range(1, surface.NbUKnots() + 1), range(1, surface.NbVKnots() + 1)
        u_spec, v_spec = surface.UKnotDistribution().name, surface.VKnotDistribution().name
        spec = _KNOT_SPEC[u_spec] if u_spec == v_spec else ".UNSPECIFIED."
        self.r.done[n] = _wrapped(n, "B_SPLINE_SURFACE_WITH_KNOTS", [
            "''", str(surface.UDegree()), str(surface.VDegree()), rows, _Enum(".UNSPECIFIED."), _FALSE, _FALSE,
            _FALSE, [str(surface.UMultiplicity(i)) for i in u], [str(surface.VMultiplicity(i)) for i in v],
            [step_real(surface.UKnot(i)) for i in u], [step_real(surface.VKnot(i)) for i in v],
            _Enum(spec)])  # its poles' line breaks: always laid out token by token
        return n


def check_supported(shape) -> None:
    """Raise `Unsupported` if `shape` (the exchange shape: a compound of shells and loose
    edges) holds a loose vertex or a face on a surface it does not write. (A curve it
    does not write raises it as it is met, the writing begun dropped.)"""
    from OCP.BRep import BRep_Tool
    from OCP.Geom import Geom_BezierSurface, Geom_Plane
    from OCP.GeomConvert import GeomConvert
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_SHELL
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS, TopoDS_Iterator

    children = TopoDS_Iterator(shape)
    while children.More():
        kind = children.Value().ShapeType()
        if kind != TopAbs_SHELL and kind != TopAbs_EDGE:
            raise Unsupported(f"a loose {kind.name.removeprefix('TopAbs_').lower()}")
        children.Next()
    faces = TopExp_Explorer(shape, TopAbs_FACE)
    while faces.More():
        surface = BRep_Tool.Surface_s(TopoDS.Face_s(faces.Current()))
        if isinstance(surface, Geom_BezierSurface):
            surface = GeomConvert.SurfaceToBSplineSurface_s(surface)
        if not isinstance(surface, Geom_Plane) and not _plain_bspline_surface(surface):
            raise Unsupported(f"a {type(surface).__name__} surface")
        faces.Next()


def _plain_bspline_surface(surface) -> bool:
    """A polynomial (not rational), open, non-periodic B-spline surface."""
    from OCP.Geom import Geom_BSplineSurface

    return isinstance(surface, Geom_BSplineSurface) and not (
        surface.IsURational() or surface.IsVRational() or surface.IsUPeriodic() or surface.IsVPeriodic()
        or surface.IsUClosed() or surface.IsVClosed())


_FRONT = """#1 = APPLICATION_PROTOCOL_DEFINITION('international standard',
  'automotive_design',2000,#2);
#2 = APPLICATION_CONTEXT(
  'core data for automotive mechanical design processes');
#3 = SHAPE_DEFINITION_REPRESENTATION(#4,#10);
#4 = PRODUCT_DEFINITION_SHAPE('','',#5);
#5 = PRODUCT_DEFINITION('design','',#6,#9);
#6 = PRODUCT_DEFINITION_FORMATION('','',#7);
"""
_AFTER_PRODUCT = """#8 = PRODUCT_CONTEXT('',#2,'mechanical');
#9 = PRODUCT_DEFINITION_CONTEXT('part definition',#2,'design');
"""
_ORIGIN = """#11 = AXIS2_PLACEMENT_3D('',#12,#13,#14);
#12 = CARTESIAN_POINT('',(0.,0.,0.));
#13 = DIRECTION('',(0.,0.,1.));
#14 = DIRECTION('',(1.,0.,-0.));
"""


def _header(model: str) -> str:
    return ("ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION(('Open CASCADE Model'),'2;1');\n"
            "FILE_NAME('Open CASCADE Shape Model','1970-01-01T00:00:00',('Author'),(\n"
            "    'Open CASCADE'),'Open CASCADE STEP processor 7.9','Open CASCADE 7.9'\n"
            "  ,'Unknown');\n"
            "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));\nENDSEC;\nDATA;\n")


def _context(first: int, uncertainty: float) -> str:
    """The representation's context, its units and uncertainty, and the product's category."""
    c, mm, rad, sr, u, cat = range(first, first + 6)
    return (complex_record(c, [("GEOMETRIC_REPRESENTATION_CONTEXT", ["3"]),
                               ("GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT", [[f"#{u}"]]),
                               ("GLOBAL_UNIT_ASSIGNED_CONTEXT", [[f"#{mm}", f"#{rad}", f"#{sr}"]]),
                               ("REPRESENTATION_CONTEXT", ["'Context #1'", "'3D Context with UNIT and UNCERTAINTY'"])])
            + f"#{mm} = ( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) );\n"
            f"#{rad} = ( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) );\n"
            f"#{sr} = ( NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT() );\n"
            + record(u, "UNCERTAINTY_MEASURE_WITH_UNIT",
                     [("LENGTH_MEASURE", [step_real(uncertainty)]), f"#{mm}", "'distance_accuracy_value'",
                      "'confusion accuracy'"])
            + f"#{cat} = PRODUCT_RELATED_PRODUCT_CATEGORY('part',$,(#7));\n")


def write_step_text(path: Path, shape, names: list[str], model: str, uncertainty: float) -> None:
    """Write the STEP file of `shape` (the exchange shape: a compound of shells, one per
    connected set of faces, and loose edges) to `path`, its faces named `names` in the
    order the shells hold them, the product named `model`, the declared uncertainty
    `uncertainty`: the file OCCT's writer writes for the exchange document. Raises
    `Unsupported` (before writing) where the shape holds what it does not write."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepTools import BRepTools_WireExplorer
    from OCP.Geom import Geom_TrimmedCurve
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FORWARD, TopAbs_REVERSED, TopAbs_SHELL
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS, TopoDS_Iterator, TopoDS_Vertex

    from .exchange_step_text import _copy

    check_supported(shape)
    FORWARD, REVERSED = TopAbs_FORWARD.value, TopAbs_REVERSED.value
    path = Path(path)
    body_path = path.with_name(path.name.removesuffix(".tmp") + ".body.tmp")  # an atomic writer's leftover name
    vertices, edges_written = _Written(), _Written()
    face_names = iter(names)
    try:
        with open(body_path, "wb") as body:
            records = _Records(body, 15)
            geometry = _Geometry(records)

            def vertex(v) -> int:
                n = vertices.number(v)
                if n:
                    return n
                n = vertices.add(v, records.reserve())
                p = geometry.point(BRep_Tool.Pnt_s(v))
                return records.put_joined(n, "VERTEX_POINT", f"'',#{p}", ["''", f"#{p}"])

            def edge_curve(edge) -> int:
                n = edges_written.number(edge)
                if n:
                    return n
                n = edges_written.add(edge, records.reserve())
                forward = edge.Oriented(TopAbs_FORWARD)
                first, last = TopoDS_Vertex(), TopoDS_Vertex()
                TopExp.Vertices_s(TopoDS.Edge_s(forward), first, last)
                v1 = vertex(first)
                v2 = vertex(last)
                c = geometry.curve(BRep_Tool.Curve_s(TopoDS.Edge_s(forward), 0.0, 0.0))
                return records.put_joined(n, "EDGE_CURVE", f"'',#{v1},#{v2},#{c},.T.",
                                          ["''", f"#{v1}", f"#{v2}", f"#{c}", _TRUE])

            def face(f) -> int:
                n = records.reserve()
                bounds = []
                wires = TopoDS_Iterator(f)
                while wires.More():
                    bound = records.reserve()
                    loop = records.reserve()
                    oriented = []
                    edges = BRepTools_WireExplorer(TopoDS.Wire_s(wires.Value()), TopoDS.Face_s(f))
                    while edges.More():
                        e = edges.Current()
                        orientation = e.Orientation().value
                        if orientation == FORWARD or orientation == REVERSED:  # not INTERNAL or EXTERNAL
                            o = records.reserve()
                            ec = edge_curve(e)
                            sense = _TRUE if orientation == FORWARD else _FALSE
                            records.put_joined(o, "ORIENTED_EDGE", f"{_STARS}#{ec},{sense}",
                                               ["''", "*", "*", f"#{ec}", sense])
                            oriented.append(f"#{o}")
                        edges.Next()
                    records.put_joined(loop, "EDGE_LOOP", f"'',({','.join(oriented)})", ["''", oriented])
                    records.put_joined(bound, "FACE_BOUND", f"'',#{loop},.T.", ["''", f"#{loop}", _TRUE])
                    bounds.append(bound)
                    wires.Next()
                s = geometry.surface(BRep_Tool.Surface_s(TopoDS.Face_s(f)))
                sense = _TRUE if f.Orientation().value == FORWARD else _FALSE
                name = step_string(next(face_names))
                refs = [f"#{b}" for b in bounds]
                return records.put_joined(n, "ADVANCED_FACE", f"{name},({','.join(refs)}),#{s},{sense}",
                                          [name, refs, f"#{s}", sense])

            def loose_edge(e) -> int:
                n = records.reserve()
                trimmed = records.reserve()
                first, last = BRep_Tool.Range_s(TopoDS.Edge_s(e))
                curve = BRep_Tool.Curve_s(TopoDS.Edge_s(e), 0.0, 0.0)
                while isinstance(curve, Geom_TrimmedCurve):
                    curve = curve.BasisCurve()
                c = geometry.curve(curve)
                p1 = geometry.point(curve.Value(first))
                p2 = geometry.point(curve.Value(last))
                records.put(trimmed, "TRIMMED_CURVE", [
                    "''", f"#{c}", [f"#{p1}", ("PARAMETER_VALUE", [step_real(first)])],
                    [f"#{p2}", ("PARAMETER_VALUE", [step_real(last)])], _TRUE, _Enum(".PARAMETER.")])
                return records.put(n, "GEOMETRIC_CURVE_SET", ["''", [f"#{trimmed}"]])

            items, loose = [], False
            children = TopoDS_Iterator(shape)
            while children.More():
                child = children.Value()
                if child.ShapeType() == TopAbs_SHELL:
                    model_number = records.reserve()
                    shell_number = records.reserve()
                    records.later(model_number)
                    records.later(shell_number)
                    faces = []
                    shell_faces = TopoDS_Iterator(child)
                    while shell_faces.More():
                        faces.append(face(shell_faces.Value()))
                        records.flush()
                        shell_faces.Next()
                    records.fill(shell_number, "OPEN_SHELL", ["''", [f"#{k}" for k in faces]])
                    records.fill(model_number, "SHELL_BASED_SURFACE_MODEL", ["''", [f"#{shell_number}"]])
                    items.append(model_number)
                elif child.ShapeType() == TopAbs_EDGE:
                    items.append(loose_edge(child))
                    loose = True
                    records.flush()
                children.Next()
            records.flush()
            context = records.next
            kind = "MANIFOLD_SURFACE_SHAPE_REPRESENTATION" if items and not loose else "SHAPE_REPRESENTATION"
            representation = record(10, kind, ["''", ["#11"] + [f"#{i}" for i in items], f"#{context}"])
            tail = _context(context, uncertainty).encode("ascii")
        with open(body_path, "rb") as body, open(path, "wb") as out:
            front = (_header(model) + _FRONT + record(7, "PRODUCT", [step_string(model), step_string(model), "''",
                                                                      ["#8"]])
                     + _AFTER_PRODUCT + representation + _ORIGIN)
            out.write(front.encode("ascii"))
            at = 0
            for number in sorted(records.late):
                _copy(body, out, at, records.late[number])
                at = records.late[number]
                out.write(records.late_text[number].encode("ascii"))
            _copy(body, out, at, None)
            out.write(tail)
            out.write(b"ENDSEC;\nEND-ISO-10303-21;\n")
    finally:
        if body_path.exists():
            os.unlink(body_path)

