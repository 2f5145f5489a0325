"""The BREP checked before it is meshed: complete, valid, and the one its manifest describes.

A mesher is handed two files it did not write. OpenCASCADE's reader loops forever on
some truncated BREP files (and gmsh's importer is the same reader), so the text is
first checked for completeness (`brep_text.read_text`), in Python. Then:

- valid: `BRepCheck_Analyzer`, through OCP (`read_brep`), unless the manifest records
  that its writer checked exactly this file valid (`valid_brep_sha256`, the SHA-256 of
  the file's bytes, matches): loading OCP costs more than a second and 300 MB, and a
  folder from `shipcad repair` was checked when it was written;
- described by the manifest (`GeometryMismatchError`): the counts of faces, edges and
  vertices, every face's area and centroid, every edge's length and midpoint, every
  vertex's position, all in the manifest's numbering (`TopExp::MapShapes`), and the
  plates each face claims against those its edges name. Without OCP loaded
  (`check_without_occ`) the BREP text gives the MapShapes numbering (which gmsh does
  not keep for vertices), the vertices' positions, the faces' edges, and the sizes and
  centres of what it describes exactly: edges on lines and circles, planar faces
  bounded by them (`brep_text`); gmsh reads the file for the rest (warped faces,
  faces with loose edges, other curves), in its numbering of faces and edges, which
  is MapShapes'. With OCP, everything from its shape.

Every refusal is a `BrepError` or a `GeometryMismatchError` with a one-line message:
bad input, not a meshing failure.
"""
from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np

from .backends import BrepError, GeometryMismatchError
from .brep_text import (
    SECTIONS,
    BrepText,
    edge_lengths_and_midpoints,
    face_areas_and_centroids,
    read_numbering,
    read_text,
)
from .manifest import Manifest

AREA_RTOL = 1e-5


def check_brep_text(path: Path) -> BrepText:
    """The file is a complete OpenCASCADE BREP text (see `brep_text.read_text`)."""
    return read_text(path)


def sha256_of(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def checked_valid_by_writer(text: BrepText, manifest: Manifest) -> bool:
    """The manifest records that its writer found exactly these bytes valid."""
    return bool(manifest.valid_brep_sha256) and manifest.valid_brep_sha256 == sha256_of(text.data)


def needs_occ(path: Path, manifest: Manifest, text: BrepText | None = None) -> bool:
    """Whether checking this BREP takes OCP (no writer's record of its validity, or
    located shapes the text walk does not follow). A damaged file needs nothing: its
    check fails on the text. `text`: the file's, read already."""
    if text is None:
        text = readable_text(path)
    if text is None:
        return False
    return not checked_valid_by_writer(text, manifest) or text.counts[b"Locations"] > 0


def readable_text(path: Path) -> BrepText | None:
    """The file's text (`read_text`), or None where it is damaged (the check says why)."""
    try:
        return read_text(path)
    except BrepError:
        return None


def read_brep(path: Path):
    """The BREP's root shape, checked by BRepCheck_Analyzer."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepTools import BRepTools
    from OCP.TopoDS import TopoDS_Shape

    shape = TopoDS_Shape()
    try:
        ok = BRepTools.Read_s(shape, str(path), BRep_Builder())
    except Exception as exc:  # OCCT's Standard_Failure family
        raise BrepError(f"{path.name}: OpenCASCADE cannot read the BREP: {type(exc).__name__}: "
                        f"{' '.join(str(exc).split())}") from None
    if not ok or shape.IsNull():
        raise BrepError(f"{path.name}: OpenCASCADE cannot read the BREP")
    if not BRepCheck_Analyzer(shape).IsValid():
        raise BrepError(f"{path.name}: the BREP is not a valid shape (BRepCheck_Analyzer)")
    return shape


def position_tolerance(manifest: Manifest) -> float:
    """How far a recorded position may be from the BREP's (the manifest rounds to 1e-6 mm)."""
    pts = np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3)
    return _tolerance_of_extremes(pts.min(axis=0) if len(pts) else None, pts.max(axis=0) if len(pts) else None,
                                  manifest.tolerance)


def _tolerance_of_extremes(low, high, tolerance) -> float:
    """`position_tolerance` from the vertices' lowest and highest coordinates (None: no vertices)."""
    diag = float(np.linalg.norm(high - low)) if low is not None else 1.0
    return max(1e-6 * diag, 1e-4, 0.05 * float(tolerance or 0.0))


def _fmt(p) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in p) + "]"


def _mismatch(text: str) -> GeometryMismatchError:
    return GeometryMismatchError(f"{text}: the manifest does not describe this BREP")


def check_counts(counts: dict[str, int], manifest: Manifest, name: str) -> None:
    listed = {"face": manifest.faces, "edge": manifest.edges, "vertex": manifest.vertices}
    for kind, n in counts.items():
        if n != len(listed[kind]):
            raise _mismatch(f"{name} has {n} {kind}s, the manifest lists {len(listed[kind])}")


def check_properties(faces: np.ndarray, edges: np.ndarray, vertices: np.ndarray, manifest: Manifest,
                     name: str) -> None:
    """Entity by entity in the manifest's numbering: faces (n, 4) area + centroid, edges
    (m, 4) length + midpoint, vertices (k, 3) positions; the first that disagrees is named."""
    tol = position_tolerance(manifest)
    for kind, got, want_size, want_point, size_word, size_unit, point_word, rtol_extra in (
        ("face", faces, [f.area for f in manifest.faces], [f.centroid for f in manifest.faces],
         "area", "mm2", "centroid", tol * tol),
        ("edge", edges, [e.length for e in manifest.edges], [e.midpoint for e in manifest.edges],
         "length", "mm", "midpoint", tol),
    ):
        want_size = np.asarray(want_size, dtype=float)
        want_point = np.asarray(want_point, dtype=float).reshape(-1, 3)
        size, point = got[:, 0], got[:, 1:4]
        bad_size = ~(np.abs(size - want_size) <= AREA_RTOL * np.maximum(np.abs(size), np.abs(want_size)) + rtol_extra)
        bad_point = ~(np.linalg.norm(point - want_point, axis=1) <= tol)
        for i in np.flatnonzero(bad_size | bad_point)[:1]:
            if bad_size[i]:
                raise _mismatch(f"{kind} {i + 1}: {size_word} {size[i]:.6g} {size_unit} in {name}, the manifest "
                                f"says {want_size[i]:.6g}")
            raise _mismatch(f"{kind} {i + 1}: {point_word} {_fmt(point[i])} in {name}, the manifest says "
                            f"{_fmt(want_point[i])}")
    want = np.array([v.xyz for v in manifest.vertices], dtype=float).reshape(-1, 3)
    for i in np.flatnonzero(~(np.linalg.norm(vertices - want, axis=1) <= tol))[:1]:
        raise _mismatch(f"vertex {i + 1}: at {_fmt(vertices[i])} in {name}, the manifest says {_fmt(want[i])}")


def check_face_sources(manifest: Manifest, edges_of_face: dict[int, list[int]]) -> None:
    """The plates the faces claim are the plates the edges name: every edge records the
    plates it bounds (a legacy web's strips keep their own ids, their edges name the web),
    so a face claiming a plate no edge knows was relabelled. (Not each face against its own
    edges: a merged plate's face may be bounded only by its neighbours' edges.)"""
    named = {s.id for e in manifest.edges for s in e.sources if s.kind == "plate"}
    for f in manifest.faces:
        claimed = {s.id for s in f.sources if s.kind == "plate"}
        if not claimed:
            continue
        known = claimed | ({f.web.web} if f.web is not None else set())
        if not known & named:
            plates = ", ".join(str(p) for p in sorted(claimed))
            raise _mismatch(f"face {f.index}: the manifest says plate {plates}, which no edge names")
    for f in manifest.faces:
        own = set(edges_of_face.get(f.index, ()))
        for e in f.embedded_edges:
            if e not in own:
                raise GeometryMismatchError(f"face {f.index}: embedded edge {e} is not an edge of that face "
                                            f"in the BREP")


# --- with gmsh and the text (no OCP) ---------------------------------------------------------

def gmsh_properties(path: Path, faces_wanted, edges_wanted,
                    keep: bool = False) -> tuple[dict, dict, tuple[int, int, int]]:
    """The faces asked for (area, centroid) and the edges asked for (length, midpoint)
    by gmsh tag, and gmsh's counts of faces, edges and vertices, read by gmsh (its OCC
    importer, healing off) in a model of its own. With `keep`, that model is left for the
    gmsh engine's import of the same file (`engines.gmsh.session.keep_for_engine`), with
    gmsh's logger started so that the engine's log holds what the reading said."""
    started, error = open_reading(path, logged=keep)
    kept = False
    try:
        if error is not None:
            raise BrepError(f"{path.name}: gmsh cannot read the BREP: {error}")
        face_props, edge_props, counts = measured_by_gmsh(faces_wanted, edges_wanted, path.name)
        if keep:
            from .engines.gmsh.session import keep_for_engine

            keep_for_engine(path, READING_MODEL, started)
            kept = True
    finally:
        if not kept:
            close_reading(started, logged=keep)
    return face_props, edge_props, counts


READING_MODEL = "geometry-check"
"""The gmsh model the check reads the BREP into."""


def open_reading(path: Path, logged: bool, curves=None) -> tuple[bool, str | None]:
    """gmsh reads `path` (its OCC importer, healing off) into a model of its own, the
    current one: whether this call initialised gmsh, and gmsh's one-line error where it
    cannot read the file (None: read). `logged`: gmsh's logger started first, at the
    engine's verbosity, so that the engine's log holds what the reading said. `curves`:
    the file parsed (`engines.gmsh.curves_model.curves_only_source`): its curves alone
    are read (`curves_model.import_curves`)."""
    import gmsh

    from .engines.gmsh.curves_model import import_curves
    from .engines.gmsh.session import HEALING_OFF, import_shapes, one_line

    started = not gmsh.isInitialized()
    if started:
        gmsh.initialize([], readConfigFiles=False, run=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        if logged:
            gmsh.option.setNumber("General.Verbosity", 2)
            gmsh.logger.start()
        gmsh.model.add(READING_MODEL)
        for option in HEALING_OFF:
            gmsh.option.setNumber(option, 0)
    except BaseException:
        if started:
            gmsh.finalize()
        raise
    try:
        if curves is not None:
            import_curves(curves)
        else:
            import_shapes(path)
            gmsh.model.occ.synchronize()
    except Exception as exc:  # gmsh raises plain Exception
        return started, one_line(exc)
    except BaseException:
        close_reading(started, logged)
        raise
    return started, None


def close_reading(started: bool, logged: bool) -> None:
    """The reading's model removed (and gmsh finalised where `open_reading` started it)."""
    import gmsh

    try:
        if logged:
            gmsh.logger.stop()
        gmsh.model.remove()
    finally:
        if started:
            gmsh.finalize()


def measured_by_gmsh(faces_wanted, edges_wanted, name: str) -> tuple[dict, dict, tuple[int, int, int]]:
    """`gmsh_properties`' answer from the current gmsh model."""
    import gmsh

    counts = tuple(len(_in_tag_order(dim, name)) for dim in (2, 1, 0))
    face_props = {t: [gmsh.model.occ.getMass(2, t), *gmsh.model.occ.getCenterOfMass(2, t)]
                  for t in faces_wanted if t <= counts[0]}
    edge_props = {}
    for t in edges_wanted:
        if t > counts[1]:
            continue
        lo, hi = gmsh.model.getParametrizationBounds(1, t)
        edge_props[t] = [gmsh.model.occ.getMass(1, t), *gmsh.model.getValue(1, t, [0.5 * (lo[0] + hi[0])])]
    return face_props, edge_props, counts


def _in_tag_order(dim: int, name: str) -> list[int]:
    import gmsh

    tags = sorted(t for _, t in gmsh.model.getEntities(dim))
    if tags != list(range(1, len(tags) + 1)):
        raise BrepError(f"{name}: gmsh numbers its entities of dimension {dim} with gaps")
    return tags


LOOSE_SHARE = 0.1
"""A planar face bounded by edges looser than `brep_text.TIGHT` (a fuzzy fuse's, on a
large model: 1.7e-6 to 2.4e-5 mm on the 30 x 30 grid, 14,400 of its faces) is measured
from the text when its edges are within this share of the check's position tolerance of
their curves and the band they leave is within this share of its area tolerance
(`AREA_RTOL`): OpenCASCADE's measure then lies within a tenth of the check's tolerances
of the text's, and gmsh need not read the file for the check (it did, for 14 s, on that grid)."""


def measure_without_occ(text: BrepText, path: Path, keep_gmsh_model: bool = False,
                        position_tol: float | None = None):
    """Faces (n, 4: area, centroid), edges (m, 4: length, midpoint), vertices (k, 3),
    each face's edges, in MapShapes' numbering, and whether gmsh was needed: what the
    text gives exactly (planar faces bounded by tight lines and arcs, edges on lines and
    circles; with the check's `position_tol`, also faces bounded by looser edges,
    `LOOSE_SHARE`) from the text, the rest from gmsh."""
    faces, edges, numbering = measured_by_text(text, path, position_tol)
    faces_left, edges_left = left_to_gmsh(faces, edges)
    if faces_left or edges_left:
        fill_in(faces, edges, numbering, gmsh_properties(path, faces_left, edges_left, keep=keep_gmsh_model),
                path.name)
    return faces, edges, numbering.vertex_xyz, numbering.face_edges, bool(faces_left or edges_left)


def measured_by_text(text: BrepText, path: Path, position_tol: float | None = None, numbering=None):
    """Faces (n, 4) and edges (m, 4) as the text measures them (NaN rows where it cannot),
    and the file's numbering (`brep_text.read_numbering`, unless given): Python alone, no gmsh."""
    if numbering is None:
        numbering = read_numbering(text, path.name)
    if position_tol is None:
        faces = face_areas_and_centroids(text, numbering)
    else:
        faces = face_areas_and_centroids(text, numbering, loose=LOOSE_SHARE * position_tol,
                                         slack_share=LOOSE_SHARE * AREA_RTOL)
    return faces, edge_lengths_and_midpoints(text, numbering), numbering


def left_to_gmsh(faces: np.ndarray, edges: np.ndarray) -> tuple[list[int], list[int]]:
    """The faces and edges (1-based) the text could not measure."""
    return ((np.flatnonzero(np.isnan(faces[:, 0])) + 1).tolist(),
            (np.flatnonzero(np.isnan(edges[:, 0])) + 1).tolist())


def fill_in(faces: np.ndarray, edges: np.ndarray, numbering, by_gmsh: tuple[dict, dict, tuple], name: str) -> None:
    """gmsh's measures (`gmsh_properties`' answer) put in the text's rows, once gmsh's
    counts are found to be the file's."""
    gmsh_faces, gmsh_edges, gmsh_counts = by_gmsh
    text_counts = (len(numbering.faces), len(numbering.edges), len(numbering.vertices))
    if gmsh_counts != text_counts:
        raise BrepError(f"{name}: gmsh reads %d faces, %d edges, %d vertices, the file holds %d, %d, %d"
                        % (gmsh_counts + text_counts))
    for t, values in gmsh_faces.items():
        faces[t - 1] = values
    for t, values in gmsh_edges.items():
        edges[t - 1] = values


def compare_with_manifest(faces, edges, vertices, edges_of_face, manifest: Manifest, name: str) -> None:
    check_counts({"face": len(faces), "edge": len(edges), "vertex": len(vertices)}, manifest, name)
    check_properties(faces, edges, vertices, manifest, name)
    check_face_sources(manifest, edges_of_face)


def check_without_occ(text: BrepText, path: Path, manifest: Manifest, keep_gmsh_model: bool = False,
                      spans: list | None = None, ahead: ReadAhead | None = None) -> bool:
    """The manifest describes this BREP (the module's docstring), without OCP; returns
    whether gmsh was needed (`measure_without_occ`). `keep_gmsh_model`: gmsh reads the
    file for the gmsh engine while the text is walked (`check_beside_reading`), and its
    model is left to the engine; `spans`: the timeline's, for that route."""
    if keep_gmsh_model:
        return check_beside_reading(text, path, manifest, [] if spans is None else spans, ahead)
    faces, edges, vertices, edges_of_face, gmsh_needed = measure_without_occ(
        text, path, False, position_tolerance(manifest))
    compare_with_manifest(faces, edges, vertices, edges_of_face, manifest, path.name)
    return gmsh_needed


def walked_and_compared(text: BrepText, numbering, path: Path, manifest: Manifest, measured=None):
    """`measured_by_text` and, where it leaves nothing to gmsh, the comparison with the
    manifest: pure Python and numpy, which can run while gmsh reads the same file.
    `measured`: the text's (faces, edges), measured already at the manifest's tolerance."""
    if measured is not None:
        faces, edges = measured
    else:
        faces, edges, numbering = measured_by_text(text, path, position_tolerance(manifest), numbering)
    left = left_to_gmsh(faces, edges)
    if not (left[0] or left[1]):
        compare_with_manifest(faces, edges, numbering.vertex_xyz, numbering.face_edges, manifest, path.name)
    return faces, edges, numbering, left


class ReadAhead:
    """A BREP read before its manifest came (`read_ahead`): its text, its records'
    numbering and gmsh's reading of it (the current gmsh model, `READING_MODEL`), with
    gmsh's answers about that model (`ModelQueries`) and the text's measures, which
    `check_beside_reading` takes in place of reading the file again once the manifest
    shows that its writer checked exactly these bytes (`usable`); `discard` otherwise.
    `shipcad run`'s repair writes geometry.brep as soon as the repaired shape is known,
    and the meshing process reads it while the repair still describes it."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.text: BrepText | None = None
        self.numbering = None
        self.started = False
        """Whether the reading initialised gmsh."""
        self.error: str | None = None
        """gmsh's one-line refusal of the file (None: read)."""
        self.held = False
        """Whether gmsh holds the reading's model (until taken or discarded)."""
        self.queries = None
        """gmsh's answers about the model (`engines.gmsh.match.ModelQueries`), for the engine."""
        self.position_tol: float | None = None
        self.measured = None
        """The text's measures of faces and edges (`measured_by_text`) at `position_tol`,
        worked out from the model's tolerance and the text's vertices as
        `position_tolerance` works it out from the manifest's: used where the two agree."""
        self.curves = None
        """The file parsed where gmsh read its curves alone (`curves_model.curves_only_source`:
        a large model whose faces the text measured), else None."""

    def measures_for(self, manifest: Manifest):
        """The text's (faces, edges) measured ahead, where measured at the manifest's
        `position_tolerance`; else None (measured again)."""
        if self.measured is None or self.position_tol != position_tolerance(manifest):
            return None
        return self.measured

    def usable(self, path: Path, manifest: Manifest) -> bool:
        """Read from `path`, and the very bytes the manifest's writer found valid, with
        no located shapes: what `check_brep` would read with gmsh now."""
        return (self.held and Path(path) == self.path and self.text is not None
                and checked_valid_by_writer(self.text, manifest) and self.text.counts[b"Locations"] == 0)

    def discard(self) -> None:
        """gmsh's reading let go (a file written again since, or a manifest that does not
        vouch for it), and what was read with it: also once the check has taken it, so that
        the text and its measures are not held while the process meshes."""
        held, self.held = self.held, False
        self.text = self.numbering = self.queries = self.measured = self.curves = None
        if held:
            close_reading(self.started, logged=True)


def read_ahead(path: Path, spans: list, tolerance: float | None = None) -> ReadAhead:
    """The text of `path` read, its records numbered, then the file read by gmsh, as
    `check_beside_reading` does (the same guards first: gmsh reads only a complete text
    whose records are sound); a file that fails them is left to the check, which reads
    it again and refuses it in its order. Given the model's `tolerance` (the manifest's
    to be), the text measures its faces and edges first (`measured_by_text`); where it
    measures them all on a large model, gmsh reads the curves alone
    (`engines.gmsh.curves_model`). Then gmsh is asked what the engine will ask of the
    model (`ModelQueries`). `spans`: the
    timeline's, for the numbering and the measures ("mesh.check") and gmsh's reading
    and answers ("mesh.import")."""
    from .engines.gmsh.curves_model import curves_only_source
    from .engines.gmsh.match import ModelQueries
    from .timeline import span
    from .worker import PROCESS

    ahead = ReadAhead(path)
    text = readable_text(ahead.path)
    if text is None or text.counts[b"Locations"] > 0:
        return ahead
    try:
        with span("mesh.check", spans, PROCESS):
            numbering = read_numbering(text, ahead.path.name)
    except BrepError:
        return ahead
    if tolerance is not None:
        with span("mesh.check", spans, PROCESS):
            try:
                ahead.position_tol = tolerance_of_points(numbering.vertex_xyz, tolerance)
                faces, edges, _ = measured_by_text(text, ahead.path, ahead.position_tol, numbering)
                ahead.measured = faces, edges
            except BrepError:  # measured again by the check, which refuses the file in its order
                ahead.measured = None
    with span("mesh.import", spans, PROCESS, time.thread_time):
        if ahead.measured is not None and not any(left_to_gmsh(*ahead.measured)):  # the check will not ask gmsh
            ahead.curves = curves_only_source(text, ahead.path.name, numbering.records)
        ahead.started, ahead.error = open_reading(ahead.path, logged=True, curves=ahead.curves)
        ahead.text, ahead.numbering, ahead.held = text, numbering, True
        if ahead.error is None:
            try:
                ahead.queries = ModelQueries()
            except Exception:  # noqa: BLE001 - gmsh's plain Exception: the engine asks again, and says why
                ahead.queries = None
    return ahead


def tolerance_of_points(xyz: np.ndarray, tolerance: float) -> float:
    """`position_tolerance` of a manifest whose vertices are at `xyz` (rounded to 1e-6 mm
    as the manifest's are: the extremes rounded are the rounded points' extremes) and
    whose tolerance is `tolerance`."""
    pts = np.asarray(xyz, dtype=float).reshape(-1, 3)
    if not len(pts):
        return _tolerance_of_extremes(None, None, tolerance)
    low = np.array([round(float(v), 6) for v in pts.min(axis=0)], dtype=float)
    high = np.array([round(float(v), 6) for v in pts.max(axis=0)], dtype=float)
    return _tolerance_of_extremes(low, high, tolerance)


def check_beside_reading(text: BrepText, path: Path, manifest: Manifest, spans: list,
                         ahead: ReadAhead | None = None) -> bool:
    """`check_without_occ` for the gmsh engine: gmsh reads the file (the engine's import,
    `open_reading`) while a thread measures the text and compares it with the manifest
    (`walked_and_compared`, `mesher.beside`: gmsh's reading lets go of the GIL); then gmsh
    measures what the text could not, and its model is left to the engine (`keep_for_engine`).
    OpenCASCADE's reader loops forever on some truncated files and crashes on some damaged
    records (a vertex without its point, a sub-shape that is not there: SIGSEGV, in gmsh
    too), so gmsh reads only a file whose text is complete (`read_text`) and whose records
    are sound (`read_numbering`), both found so first.
    The refusals are the sequential check's, in its order: the text's and the
    comparison's first, then gmsh's where the check needed gmsh; where it did not, a
    file gmsh cannot read is left to the engine's import to refuse, as before.
    `ahead`: this file's numbering and gmsh's reading, done before the manifest came
    (`read_ahead`; `ReadAhead.usable`), taken instead of done again. On a large model
    gmsh reads the curves alone (`engines.gmsh.curves_model`), and the whole file after
    the walk where the text leaves faces or edges for gmsh to measure."""
    from .beside import Beside
    from .engines.gmsh.curves_model import curves_only_source
    from .engines.gmsh.session import keep_for_engine
    from .timeline import span
    from .worker import PROCESS

    measured = None
    if ahead is not None:
        numbering, measured = ahead.numbering, ahead.measures_for(manifest)
    else:
        with span("mesh.check", spans, PROCESS):
            numbering = read_numbering(text, path.name)
    walk = Beside(lambda: walked_and_compared(text, numbering, path, manifest, measured), "mesh.check", spans,
                  PROCESS)
    started = False
    try:
        if ahead is not None:
            started, error, curves, queries = ahead.started, ahead.error, ahead.curves, ahead.queries
            ahead.held = False  # its model is this check's now
        else:
            with span("mesh.import", spans, PROCESS, time.thread_time):
                curves, queries = curves_only_source(text, path.name, numbering.records), None
                started, error = open_reading(path, logged=True, curves=curves)
    finally:
        walk.wait()
    kept = False
    try:
        with span("mesh.check", spans, PROCESS, time.thread_time):
            faces, edges, numbering, (faces_left, edges_left) = walk.result()
            gmsh_needed = bool(faces_left or edges_left)
            if gmsh_needed and curves is not None:  # gmsh measures faces: the whole file it is
                close_reading(started, logged=True)
                started, curves, queries = False, None, None
                with span("mesh.import", spans, PROCESS, time.thread_time):
                    started, error = open_reading(path, logged=True)
            if gmsh_needed:
                if error is not None:
                    raise BrepError(f"{path.name}: gmsh cannot read the BREP: {error}")
                fill_in(faces, edges, numbering, measured_by_gmsh(faces_left, edges_left, path.name), path.name)
                compare_with_manifest(faces, edges, numbering.vertex_xyz, numbering.face_edges, manifest, path.name)
            if error is None:
                keep_for_engine(path, READING_MODEL, started, numbering.face_edges, queries, curves)
                kept = True
    finally:
        if not kept:
            close_reading(started, logged=True)
    return gmsh_needed


# --- with OCP --------------------------------------------------------------------------------

def _indexed_map(shape, kind):
    from OCP.TopExp import TopExp
    from OCP.TopTools import TopTools_IndexedMapOfShape

    shapes = TopTools_IndexedMapOfShape()
    TopExp.MapShapes_s(shape, kind, shapes)
    return shapes


def _face_properties(face) -> list[float]:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, props)
    c = props.CentreOfMass()
    return [props.Mass(), c.X(), c.Y(), c.Z()]


def _edge_properties(edge) -> list[float]:
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopoDS import TopoDS

    props = GProp_GProps()
    BRepGProp.LinearProperties_s(edge, props)
    curve = BRepAdaptor_Curve(TopoDS.Edge_s(edge))
    p = curve.Value((curve.FirstParameter() + curve.LastParameter()) / 2)
    return [props.Mass(), p.X(), p.Y(), p.Z()]


def _vertex_point(vertex) -> list[float]:
    from OCP.BRep import BRep_Tool
    from OCP.TopoDS import TopoDS

    p = BRep_Tool.Pnt_s(TopoDS.Vertex_s(vertex))
    return [p.X(), p.Y(), p.Z()]


def measure_with_occ(shape):
    """Faces (n, 4), edges (m, 4), vertices (k, 3) and each face's edges of an OCP shape,
    in MapShapes' numbering (as `measure_without_occ`)."""
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX

    faces, edges, vertices = (_indexed_map(shape, code) for code in (TopAbs_FACE, TopAbs_EDGE, TopAbs_VERTEX))
    return (np.array([_face_properties(faces.FindKey(i)) for i in range(1, faces.Extent() + 1)]).reshape(-1, 4),
            np.array([_edge_properties(edges.FindKey(i)) for i in range(1, edges.Extent() + 1)]).reshape(-1, 4),
            np.array([_vertex_point(vertices.FindKey(i)) for i in range(1, vertices.Extent() + 1)]).reshape(-1, 3),
            face_edges(faces, edges))


def check_against_manifest(shape, manifest: Manifest, name: str = "geometry.brep") -> None:
    """The manifest describes this OCP shape, entity by entity, in its own numbering."""
    faces, edges, vertices, edges_of_face = measure_with_occ(shape)
    check_counts({"face": len(faces), "edge": len(edges), "vertex": len(vertices)}, manifest, name)
    check_properties(faces, edges, vertices, manifest, name)
    check_face_sources(manifest, edges_of_face)


def face_edges(faces, edges) -> dict[int, list[int]]:
    """Manifest face index -> the manifest indices of its edges (boundary and embedded)."""
    from OCP.TopAbs import TopAbs_EDGE

    out = {}
    for i in range(1, faces.Extent() + 1):
        own = _indexed_map(faces.FindKey(i), TopAbs_EDGE)
        out[i] = sorted(edges.FindIndex(own.FindKey(k)) for k in range(1, own.Extent() + 1))
    return out


def check_brep(path: Path, manifest: Manifest, keep_gmsh_model: bool = False, spans: list | None = None,
               text: BrepText | None = None, ahead: ReadAhead | None = None) -> str:
    """All the checks, in order: complete text, a valid shape, the manifest's shape.
    Returns how validity was established: "BRepCheck_Analyzer" (OCP loaded) or
    "writer" (the manifest's digest matched; gmsh and the text did the rest).
    `keep_gmsh_model`: the gmsh engine meshes next in this process, and gmsh reads the
    file for it during the check (`check_without_occ`). `spans`: the timeline's, given
    the check's ("mesh.check") and gmsh's reading beside it ("mesh.import"). `text`: the
    file's text, read already (`read_text`). `ahead`: the file read before the manifest
    came (`read_ahead`): taken where it is `usable` and gmsh is to keep its model, else
    let go here."""
    from .timeline import clock, process_cpu
    from .worker import PROCESS

    spans = [] if spans is None else spans
    began: tuple | None = (clock(), process_cpu())

    def check_span_ends() -> None:
        spans.append(("mesh.check", PROCESS, began[0], clock(), process_cpu() - began[1]))

    if ahead is not None and not (keep_gmsh_model and ahead.usable(path, manifest)):
        ahead.discard()
        ahead = None
    if ahead is not None:
        text = ahead.text
    try:
        text = read_text(path) if text is None else text
        if checked_valid_by_writer(text, manifest) and text.counts[b"Locations"] == 0:
            if keep_gmsh_model:  # from here on the check records its own spans, beside gmsh's reading
                check_span_ends()
                began = None
            check_without_occ(text, path, manifest, keep_gmsh_model, spans, ahead)
            return "writer"
        shape = read_brep(path)
        check_against_manifest(shape, manifest, path.name)
        return "BRepCheck_Analyzer"
    finally:
        if began is not None:
            check_span_ends()


__all__ = ["SECTIONS", "ReadAhead", "check_against_manifest", "check_brep", "check_brep_text", "check_without_occ",
           "measure_with_occ", "measure_without_occ", "needs_occ", "read_ahead", "read_brep",
           "sha256_of"]
