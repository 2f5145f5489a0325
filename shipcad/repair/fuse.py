"""The one tolerant general fuse, and what came out of it from what went in.

All plates, rods, imprint lines, web split lines, virtual stiffeners and response
points go into ONE general fuse (`BOPAlgo_Builder`) with a fuzzy value equal to the
modelling tolerance; on a large model it runs by regions (`regions.py`), which gives
the same result in a fraction of the memory. Provenance is read from the operation's
own history (`Modified`, `IsDeleted`) for the arguments and for their sub-shapes, never
guessed. Only the history is kept (`FuseHistory`): the builder, whose data
structures are several times the result's size, is dropped as soon as it is done.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from OCP.BOPAlgo import BOPAlgo_Builder
from OCP.BRep import BRep_Builder
from OCP.BRepTools import BRepTools
from OCP.BOPTools import BOPTools_AlgoTools
from OCP.IntTools import IntTools_Context
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_INTERNAL, TopAbs_SOLID, TopAbs_VERTEX
from OCP.TopExp import TopExp, TopExp_Explorer
from OCP.TopoDS import TopoDS, TopoDS_Compound, TopoDS_Iterator, TopoDS_Shape
from OCP.TopTools import (
    TopTools_DataMapOfShapeInteger,
    TopTools_DataMapOfShapeListOfShape,
    TopTools_IndexedDataMapOfShapeListOfShape,
    TopTools_IndexedMapOfShape,
    TopTools_ListOfShape,
    TopTools_MapOfShape,
)

from ..errors import GeometryError
from .faces import Piece
from .pcurves import store_on_planes


class FuseHistory:
    """What became of every argument of one general fuse and of its sub-shapes, read from
    the builder's images of what it split or merged: the answers OCCT's own history gives
    (`BOPAlgo_Builder::History`, which `SetToFillHistory` builds), without what it costs.
    OCCT's history also lists the shapes each one generated, and finding those compares
    every shape touched with every edge/edge and edge/face interference: quadratic in the
    size of one fuse (5 s of the 30 x 30 grid's last fuse; the repair never asks for them).

    A shape is modified into its images that the result holds, removed when it has none
    there and is not there itself, else kept; the answers are found once, for every
    sub-shape of the arguments, and only they are kept (as OCCT's history keeps them).
    An image is turned as the shape is where the fuse met it first
    (`BOPTools_AlgoTools::IsSplitToReverse`; a vertex takes its orientation), whatever
    the orientation asked about; a shape kept is answered as asked. That is OCCT's rule
    for an argument and for a sub-shape met in one orientation only (a rod, a response
    point); a sub-shape a face holds both ways (an edge two faces of a web share) may be
    answered turned the other way, and is only ever looked up by identity (`IsSame`)."""

    def __init__(self, images: TopTools_DataMapOfShapeListOfShape, result: TopoDS_Shape,
                 arguments: list[TopoDS_Shape]):
        """`images`: the builder's (`argument_images`)."""
        # found at once for every sub-shape, so that only the answers stay (as in OCCT's
        # history), not maps of every argument's and the result's sub-shapes. The loop
        # runs over every sub-shape of the arguments (30 x 30 grid: 578,000 over its 36
        # fuses), so it asks OCCT as little as it can: a shape neither split nor gone
        # costs one lookup in each map
        in_result = all_sub_shapes([result])
        in_arguments = all_sub_shapes(arguments)
        context = IntTools_Context()
        self._modified = TopTools_DataMapOfShapeInteger()
        """Shape -> its place in `_images`, the modified shapes' images as Python tuples:
        a TopTools list costs six calls to read back, once per question."""
        self._images: list[tuple[TopoDS_Shape, ...]] = []
        self._removed = TopTools_MapOfShape()
        key, bound, find, held = in_arguments.FindKey, images.IsBound, images.Find, in_result.Contains
        reverse = BOPTools_AlgoTools.IsSplitToReverse_s
        for i in range(1, in_arguments.Extent() + 1):
            met = key(i)
            if bound(met):
                kind = met.ShapeType()
                if kind not in WITH_HISTORY:
                    continue
                kept = []
                for split in to_list(find(met)):
                    if not held(split):
                        continue
                    if kind == TopAbs_VERTEX:
                        split = split.Oriented(met.Orientation())
                    elif reverse(split, met, context, 0):
                        split = split.Reversed()
                    kept.append(split)
                if kept:
                    self._modified.Bind(met, len(self._images))
                    self._images.append(tuple(kept))
                elif not held(met):
                    self._removed.Add(met)
            elif not held(met) and met.ShapeType() in WITH_HISTORY:
                self._removed.Add(met)

    def images(self, shape: TopoDS_Shape) -> list[TopoDS_Shape]:
        if self._modified.IsBound(shape):
            return list(self._images[self._modified.Find(shape)])
        if self._removed.Contains(shape):
            return []
        return [shape]

    def modified(self, shape: TopoDS_Shape) -> tuple[TopoDS_Shape, ...] | None:
        """The images of a shape the fuse modified; None for one it kept or removed."""
        if self._modified.IsBound(shape):
            return self._images[self._modified.Find(shape)]
        return None

    def removed(self, shape: TopoDS_Shape) -> bool:
        return self._removed.Contains(shape)


WITH_HISTORY = (TopAbs_VERTEX, TopAbs_EDGE, TopAbs_FACE, TopAbs_SOLID)
"""The kinds of shape OCCT keeps a history of (`BRepTools_History::IsSupportedType`)."""


def argument_images(builder: BOPAlgo_Builder) -> TopTools_DataMapOfShapeListOfShape:
    """A copy of the builder's images (what it split or merged, and into what), so that
    the builder can be freed before the history is made from them (`FuseHistory`: its
    maps of every sub-shape made beside the builder's data structure took 32 MB of the
    30 x 30 grid's last fuse, the repair's peak)."""
    return TopTools_DataMapOfShapeListOfShape(builder.Images())


class FuseAnswer:
    """What a fuse's answers (`FuseOutput`, `regions.RegionFuse`) share: images through a
    local operation first, and the history let go of once nothing more is asked of it."""

    let_go = False
    """Whether the history was let go of (`let_go_of_history`)."""

    def images(self, shape: TopoDS_Shape, piece: Piece | None = None) -> list[TopoDS_Shape]:
        raise NotImplementedError

    def images_through(self, local: "FuseOutput | None", shape: TopoDS_Shape, piece: Piece | None = None
                       ) -> list[TopoDS_Shape]:
        """Images of `shape` through a local operation first (if any), then this one."""
        if local is None:
            return self.images(shape, piece)
        return [image for mid in local.images(shape) for image in self.images(mid, piece)]

    def let_go_of_history(self) -> None:
        """Free the history (the result stays): nothing is asked of it any more."""
        self._drop_history()
        self.let_go = True

    def _drop_history(self) -> None:
        raise NotImplementedError

    def _history_held(self) -> None:
        if self.let_go:
            raise RuntimeError("internal: the fuse's history was let go of")


@dataclass
class FuseOutput(FuseAnswer):
    history: FuseHistory | None
    """What became of every argument and sub-shape; None: a single argument, unchanged."""
    result: TopoDS_Shape
    warnings: list[str] = field(default_factory=list)
    valid: bool | None = None
    """BRepCheck_Analyzer's verdict on `result`, once checked."""
    info: dict = field(default_factory=dict)
    """How the fuse ran (`regions`, for a fuse by regions)."""
    verdict: object = None
    """The check of `result` begun beside its description (`validity.Verdict`), where asked for."""

    def images(self, shape: TopoDS_Shape, piece: Piece | None = None) -> list[TopoDS_Shape]:
        """What `shape` (an argument or any of its sub-shapes) became in the result
        (`piece`, the argument it belongs to, matters only to a fuse by regions)."""
        self._history_held()
        return history_images(self.history, shape)

    def _drop_history(self) -> None:
        self.history = None


@dataclass
class SplitInSteps:
    """Two local splits one after the other (`webs.split_in_sections`), answered as one:
    what the first made of a shape, each piece as the second split it."""
    first: FuseOutput
    second: FuseOutput

    @property
    def result(self) -> TopoDS_Shape:
        return self.second.result

    @property
    def warnings(self) -> list[str]:
        return self.first.warnings + self.second.warnings

    def images(self, shape: TopoDS_Shape, piece: Piece | None = None) -> list[TopoDS_Shape]:
        return [image for mid in self.first.images(shape) for image in self.second.images(mid)]


def history_images(history: FuseHistory | None, shape: TopoDS_Shape) -> list[TopoDS_Shape]:
    if history is None:
        return [shape]
    return history.images(shape)


def general_fuse(pieces: list[Piece], fuzzy: float, parallel: bool = True, shapes_per_region: int | None = None,
                 cell_checks=None):
    """The fuse of all pieces: by regions on a large model (`regions.regions_for`), else
    in one operation. Either answers `images(shape, piece)` and holds `result`.
    `cell_checks`: a `validity.CellChecks` that checks a fuse by regions' cells meanwhile.

    The pieces' edges are given their curves on their planes first, all at once
    (`pcurves.store_on_planes`: before any cell's check is forked, which would make every
    page they sit on be copied). The result's edges keep them, for its checks and its
    description; the BREP is written without them (`outputs.write_repaired_brep`)."""
    from .regions import SHAPES_PER_REGION, region_fuse, regions_for

    store_on_planes([p.shape for p in pieces])
    per_region = shapes_per_region or SHAPES_PER_REGION
    grid = regions_for(pieces, per_region, 2 * per_region)
    if grid is not None:
        return region_fuse(pieces, grid, fuzzy, parallel, cell_checks)
    return general_fuse_shapes([p.shape for p in pieces], fuzzy, parallel, store=False)


def general_fuse_shapes(shapes: list[TopoDS_Shape], fuzzy: float, parallel: bool = True,
                        store: bool = True) -> FuseOutput:
    """`store`: the shapes' edges given their curves on their planes first
    (`pcurves.store_on_planes`; a non-destructive fuse would project them again at every
    use); they stay on the result's edges."""
    if len(shapes) < 2:
        return FuseOutput(None, compound(shapes))
    if store:
        store_on_planes(shapes)
    builder = BOPAlgo_Builder()
    for shape in shapes:
        builder.AddArgument(shape)
    builder.SetFuzzyValue(fuzzy)
    builder.SetNonDestructive(True)
    builder.SetRunParallel(parallel)
    builder.SetUseOBB(True)
    builder.SetToFillHistory(False)  # FuseHistory answers what the repair asks of it
    builder.Perform()
    if builder.HasErrors():
        raise GeometryError(f"the general fuse of {len(shapes)} shapes failed: {_report_text(builder, errors=True)}")
    warnings = []
    if builder.HasWarnings():
        warnings.append(f"general fuse: {_report_text(builder, errors=False)}")
    result = builder.Shape()
    images = argument_images(builder)
    del builder  # its data structure freed before the history is made (`argument_images`)
    return FuseOutput(FuseHistory(images, result, shapes), result, warnings)


FACES_PER_CHECK = 2000
"""`is_valid` checks this many faces at a time."""


def is_valid(shape: TopoDS_Shape, parallel: bool = True, faces_per_check: int = FACES_PER_CHECK,
             skip: TopTools_IndexedMapOfShape | None = None) -> bool:
    """BRepCheck_Analyzer's verdict on a compound of faces, edges and vertices, reached a
    batch of faces at a time (each with its wires, edges and vertices), then the edges
    outside faces and the vertices outside edges. Each check concerns one shape or one
    shape within a face that holds it, so the batches together make every check the
    whole shape's analyzer makes; its results for every sub-shape at once took 640 MB
    on the 30 x 30 grid, the repair's peak. `parallel`: OCCT's threads in each batch.
    `skip`: faces found valid already (the same face, `IsSame`, holds the same wires,
    edges and vertices, so its checks say the same): left out."""
    from OCP.BRepCheck import BRepCheck_Analyzer

    faces = shape_map(shape, TopAbs_FACE)
    keys = [faces.FindKey(i) for i in range(1, faces.Extent() + 1)]
    if skip is not None and skip.Extent():
        keys = [face for face in keys if not skip.Contains(face)]
    batches = [keys[start:start + faces_per_check] for start in range(0, len(keys), faces_per_check)]
    batches.append(_outside(shape, TopAbs_EDGE, TopAbs_FACE) + _outside(shape, TopAbs_VERTEX, TopAbs_EDGE))
    return all(BRepCheck_Analyzer(compound(batch), True, parallel).IsValid() for batch in batches if batch)


def _outside(shape: TopoDS_Shape, kind, container) -> list[TopoDS_Shape]:
    """The sub-shapes of `kind` that no sub-shape of kind `container` holds, each once."""
    found = TopTools_IndexedMapOfShape()
    explorer = TopExp_Explorer(shape, kind, container)
    while explorer.More():
        found.Add(explorer.Current())
        explorer.Next()
    return [found.FindKey(i) for i in range(1, found.Extent() + 1)]


def raise_edge_tolerances(result: TopoDS_Shape, fuzzy: float) -> list[dict] | None:
    """Make the faces BRepCheck finds invalid valid again, where the only fault is an
    edge whose curve strays from a face it bounds by more than its tolerance but not
    by more than the fuzzy value: the fuse took the edge as lying on the face and set
    its tolerance a little short of the true distance (a plate edge passing 0.6 mm
    under a flange strip's corner, say). Raising the tolerance to that distance is
    what the fuse meant; topology and history are kept. Returns the edges raised
    (midpoint, old and new tolerance), or None when a face stays invalid."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepCheck import BRepCheck_Analyzer

    raised = []
    builder = BRep_Builder()
    for face in map(TopoDS.Face_s, sub_shapes(result, TopAbs_FACE)):
        if BRepCheck_Analyzer(face).IsValid():
            continue
        for e in map(TopoDS.Edge_s, sub_shapes(face, TopAbs_EDGE)):
            tolerance = BRep_Tool.Tolerance_s(e)
            distance = _curve_on_face_distance(e, face)
            if tolerance < distance <= fuzzy:
                builder.UpdateEdge(e, distance * 1.05)
                mid = _midpoint(e)
                raised.append({"midpoint": [round(c, 3) for c in mid], "tolerance_mm": round(tolerance, 6),
                               "raised_to_mm": round(distance * 1.05, 6)})
        if not BRepCheck_Analyzer(face).IsValid():
            return None
    return raised


def _curve_on_face_distance(e, face, samples: int = 50) -> float:
    """Largest distance between an edge's 3D curve and its curve on the face."""
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    curve, on_face = BRepAdaptor_Curve(e), BRepAdaptor_Curve(e, face)
    a, b = curve.FirstParameter(), curve.LastParameter()
    return max(curve.Value(t).Distance(on_face.Value(t)) for t in (a + (b - a) * k / samples for k in range(samples + 1)))


def _midpoint(e) -> tuple[float, float, float]:
    from OCP.BRepAdaptor import BRepAdaptor_Curve

    curve = BRepAdaptor_Curve(e)
    p = curve.Value(0.5 * (curve.FirstParameter() + curve.LastParameter()))
    return p.X(), p.Y(), p.Z()


def _report_text(builder, errors: bool) -> str:
    from OCP.Message import Message_Gravity

    report = builder.GetReport()
    gravity = Message_Gravity.Message_Fail if errors else Message_Gravity.Message_Warning
    names = []
    for alert in report.GetAlerts(gravity):
        names.append(alert.GetMessageKey())
    return ", ".join(sorted(set(names))) or "no detail"


def to_list(shapes: TopTools_ListOfShape) -> list[TopoDS_Shape]:
    """A TopTools list as a Python list (pybind's own iteration of it is very slow: 270 us
    for two shapes). Most lists a fuse gives hold one or two shapes: read from both ends."""
    size = shapes.Size()
    if size == 0:
        return []
    if size == 1:
        return [shapes.First()]
    if size == 2:
        return [shapes.First(), shapes.Last()]
    copy = TopTools_ListOfShape(shapes)
    out = []
    while not copy.IsEmpty():
        out.append(copy.First())
        copy.RemoveFirst()
    return out


def all_sub_shapes(shapes) -> TopTools_IndexedMapOfShape:
    """Every sub-shape of `shapes` (themselves too), each once, in the order
    `TopExp.MapShapes` meets them: the same places in any process holding the same shapes."""
    m = TopTools_IndexedMapOfShape()
    for shape in shapes:
        TopExp.MapShapes_s(shape, m)
    return m


def shape_map(shape: TopoDS_Shape, kind) -> TopTools_IndexedMapOfShape:
    m = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, kind, m)
    return m


def ancestors(shape: TopoDS_Shape, sub, parent) -> TopTools_IndexedDataMapOfShapeListOfShape:
    m = TopTools_IndexedDataMapOfShapeListOfShape()
    TopExp.MapShapesAndAncestors_s(shape, sub, parent, m)
    return m


def compound(shapes) -> TopoDS_Compound:
    builder = BRep_Builder()
    comp = TopoDS_Compound()
    builder.MakeCompound(comp)
    for s in shapes:
        builder.Add(comp, s)
    return comp


def children(shape: TopoDS_Shape) -> list[TopoDS_Shape]:
    """The shapes a compound (or any shape) holds directly, in order (`TopoDS_Iterator`)."""
    out = []
    it = TopoDS_Iterator(shape)
    while it.More():
        out.append(it.Value())
        it.Next()
    return out


def sub_shapes(shape: TopoDS_Shape, kind) -> list[TopoDS_Shape]:
    out = []
    explorer = TopExp_Explorer(shape, kind)
    while explorer.More():
        out.append(explorer.Current())
        explorer.Next()
    return out


def internal_edges(face: TopoDS_Shape) -> list[TopoDS_Shape]:
    return [e for e in sub_shapes(face, TopAbs_EDGE) if e.Orientation() == TopAbs_INTERNAL]


def internal_vertices(face: TopoDS_Shape) -> list[TopoDS_Shape]:
    """Vertices embedded in a face on their own (not ends of its edges)."""
    on_edges = TopTools_IndexedMapOfShape()
    for e in sub_shapes(face, TopAbs_EDGE):
        TopExp.MapShapes_s(e, TopAbs_VERTEX, on_edges)
    out = []
    explorer = TopExp_Explorer(face, TopAbs_VERTEX, TopAbs_EDGE)
    while explorer.More():
        v = explorer.Current()
        if not on_edges.Contains(v):
            out.append(v)
        explorer.Next()
    return out


def outer_and_inner_edges(face: TopoDS_Shape) -> tuple[list, list]:
    outer = BRepTools.OuterWire_s(TopoDS.Face_s(face))
    outer_edges = sub_shapes(outer, TopAbs_EDGE)
    outer_map = TopTools_IndexedMapOfShape()
    for e in outer_edges:
        outer_map.Add(e)
    inner = [e for e in sub_shapes(face, TopAbs_EDGE) if not outer_map.Contains(e)]
    return outer_edges, inner


__all__ = [
    "FuseOutput", "FuseHistory", "children", "general_fuse", "general_fuse_shapes", "history_images", "is_valid", "shape_map", "ancestors", "compound", "sub_shapes", "internal_edges",
    "internal_vertices", "outer_and_inner_edges", "to_list", "TopAbs_EDGE", "TopAbs_FACE", "TopAbs_VERTEX",
]
