"""The webs' local splits shared with a forked child, on the second core.

Splitting each web into its strips (`webs.web_pieces`: a small exact fuse of the web's
face, its split lines and its lines across) is most of the repair's build step: 14.8 s
of CPU for the 30 x 30 grid's 960 webs, 3.6 s for the 15 x 15 grid's 255, on one core
while the other waits. On a large model (`sent_apart`) a child forked once the webs'
layouts are known splits webs from the back of the list while this process splits
them from the front (`WebQueue`: neither waits for the other beyond one web), after the
other plates, and the child's pieces come back as bytes:

- the shapes as OCCT's binary format writes them (`BinTools`: every coordinate,
  tolerance and curve, the edges the strips share still shared);
- the local split's history as an index table (`KnownImages`): the description asks
  it only for the images of the web's own edges, its split lines and its lines across,
  which are all sub-shapes of what is sent, so each is sent as its place in the sent
  compound's map of sub-shapes.

Reading a shape back normalises every direction again, which can move its last bit
(a slanted web's lines). So on a large model every web is packed and unpacked, by
whichever process split it and whether or not a child could be forked (`can_fork`):
the repair's bytes never depend on which process split a web
(`tests/test_build_apart.py`). A child that dies unheard (its memory, a signal) leaves
the webs it took to this process; a web that cannot be split fails the build as it
would have, the first in the plates' id order.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, replace
from functools import partial

from OCP.BinTools import BinTools
from OCP.TopAbs import TopAbs_EDGE, TopAbs_Orientation
from OCP.TopoDS import TopoDS_Shape
from OCP.TopTools import TopTools_DataMapOfShapeListOfShape, TopTools_IndexedMapOfShape, TopTools_ListOfShape

from ..errors import GeometryError
from .faces import Piece
from .fuse import all_sub_shapes, children, compound, sub_shapes, to_list
from .two_processes import ForkedWork, TwoEndQueue, can_fork

APART_FROM_SECONDS = 1.0
"""The webs are split as a large model's (`sent_apart`) when their splits are estimated
at this much CPU or more (`split_seconds`; G1's 15 webs: 0.16 s, the 15 x 15 grid's 255:
3.6 s)."""


def split_seconds(openings: int, lines_across: int) -> float:
    """The estimated CPU of one web's split, fitted on the generated grids' webs
    (within 4 % of the 15 x 15 grid's total, 11 % of the 30 x 30 grid's)."""
    return 0.0025 * (1 + openings) + 0.0008 * lines_across


class KnownImages:
    """A web's local split answered for its own edges, its split lines and its lines
    across (what `describe.edge_provenance` asks of `Piece.local`), as the split's
    history answers them; any other shape is answered as itself."""

    def __init__(self, table: TopTools_DataMapOfShapeListOfShape):
        self._table = table

    def images(self, shape: TopoDS_Shape) -> list[TopoDS_Shape]:
        if self._table.IsBound(shape):
            return to_list(self._table.Find(shape))
        return [shape]


@dataclass(frozen=True)
class PackedWeb:
    """A web's piece as bytes: the compound (strips, built face, split lines, lines
    across) and, for each edge asked about, its images as places in that compound's map."""

    shapes: bytes
    images: tuple[tuple[int, tuple[tuple[int, int], ...]], ...]
    fields: Piece
    """The piece's other fields (its shapes set to None)."""


_SHAPE_FIELDS = dict(shape=None, original=None, local=None, faces=[], split_edges=[], stiffener_edges=[])


def pack(piece: Piece) -> PackedWeb:
    whole = compound([piece.shape, piece.original, compound(piece.split_edges), compound(piece.stiffener_edges)])
    places = all_sub_shapes([whole])
    asked = TopTools_IndexedMapOfShape()
    for edge in sub_shapes(piece.original, TopAbs_EDGE) + piece.split_edges + piece.stiffener_edges:
        asked.Add(edge)
    rows = []
    for k in range(1, asked.Extent() + 1):
        edge = asked.FindKey(k)
        images = tuple((places.FindIndex(image), int(image.Orientation())) for image in piece.local.images(edge))
        # an image outside the compound (a split line's part inside an opening) is in no
        # argument of the general fuse: it answers as itself there and is in no output
        rows.append((places.FindIndex(edge), tuple(image for image in images if image[0])))
    data = io.BytesIO()
    BinTools.Write_s(whole, data)
    return PackedWeb(data.getvalue(), tuple(rows), replace(piece, **_SHAPE_FIELDS))


def unpack(packed: PackedWeb) -> Piece:
    whole = TopoDS_Shape()
    BinTools.Read_s(whole, io.BytesIO(packed.shapes))
    shape, original, splits, across = children(whole)
    places = all_sub_shapes([whole])
    table = TopTools_DataMapOfShapeListOfShape()
    for key, images in packed.images:
        found = TopTools_ListOfShape()
        for place, orientation in images:
            found.Append(places.FindKey(place).Oriented(TopAbs_Orientation(orientation)))
        table.Bind(places.FindKey(key), found)
    return replace(packed.fields, shape=shape, original=original, local=KnownImages(table), faces=children(shape),
                   split_edges=children(splits), stiffener_edges=children(across))


def sent_apart(costs: list[float]) -> bool:
    """Whether webs estimated at `costs` seconds (`split_seconds`) are split as large
    models' are: each one packed and unpacked (`pack`, `unpack`), by whichever process
    split it, so that the bytes never depend on which did or on whether a child could
    be forked (`can_fork`)."""
    return sum(costs) >= APART_FROM_SECONDS


class WebQueue(TwoEndQueue):
    """The webs to split, in id order (`TwoEndQueue`)."""


class WebsApart(ForkedWork):
    """A child forked now splits webs from the back of `queue` (`build(ident)` ->
    (pieces, layout)) until the queue is empty; `results()` -> (id -> (packed pieces,
    layout), id -> failure message) of the webs it took, or None where it ended unheard
    (`WebQueue.taken_from_back` then says which webs it had taken)."""

    def __init__(self, queue: WebQueue, build):
        super().__init__(partial(split_webs, queue.take_back, build, True))


def split_all(webs: list[int], costs: list[float], build, meanwhile, taken=None, apart: bool = True):
    """Every web of `webs` (ids in order; `costs`, their `split_seconds`) split by
    `build(ident)` -> (pieces, layout): on a large model (`sent_apart`) shared with a
    child where one can be forked, this process running `meanwhile()` first, then
    taking webs from the front (`taken(count)`: how many are taken so far, for the
    progress). Returns id -> (pieces, layout), id -> message of each web that failed,
    and what `meanwhile()` returned. `apart`: False never packs nor forks."""
    packed = apart and sent_apart(costs)
    try:
        queue = WebQueue(webs, shared=packed and can_fork())
    except OSError:  # no shared semaphore here (a system without /dev/shm): no child either
        queue = WebQueue(webs, shared=False)
    child = WebsApart(queue, build) if queue.shared else None
    try:
        done_meanwhile = meanwhile()

        def take():
            if taken is not None:
                taken(queue.taken())
            return queue.take_front()

        built, failed = split_webs(take, build, packed)
        if child is not None:
            answer = child.results()
            if answer is None:  # the child ended unheard: the webs it took are split here
                answer = split_webs(partial(next, iter(queue.taken_from_back()), None), build, packed)
            child = None
            built.update(answer[0])
            failed.update(answer[1])
    finally:
        if child is not None:
            child.abandon()
    if packed:
        for ident in webs:
            if ident in built:
                pieces, lay = built[ident]
                built[ident] = ([unpack(p) for p in pieces], lay)
    return built, failed, done_meanwhile


def split_webs(take, build, packed: bool = False):
    """Webs split as `take()` gives them until it gives None: id -> (pieces, layout)
    (`packed`: the pieces as `PackedWeb`s) and id -> message of those that failed."""
    built, failed = {}, {}
    while (ident := take()) is not None:
        try:
            pieces, lay = build(ident)
        except GeometryError as exc:
            failed[ident] = str(exc)
            continue
        built[ident] = ([pack(p) for p in pieces] if packed else pieces, lay)
    return built, failed


__all__ = ["APART_FROM_SECONDS", "KnownImages", "PackedWeb", "WebQueue", "WebsApart", "pack", "split_seconds", "sent_apart",
           "split_all", "split_webs", "unpack", "can_fork"]
