"""A straight edge's tangents come from its chord (`match._chord`: two gmsh calls less
per edge), within the manifest's rounding (`STRAIGHT_SLACK`): before it, the rounding of
lengths, midpoints and vertices to 6 decimals put half the 30 x 30 grid's straight edges
past the test, each then asked of gmsh. A chord's direction must be gmsh's own."""
from __future__ import annotations

import numpy as np

from mesher import manifest as manifest_io
from mesher.engines.gmsh import match
from mesher.engines.gmsh.session import Session, import_brep

from conftest import FIXTURES, reference_file


def _repaired(tmp_path, path):
    from shipcad.api import repair_file

    repair_file(path, tmp_path, force=True)
    return tmp_path


def _chords_and_derivatives(folder):
    import gmsh

    man = manifest_io.read(folder / "manifest.json")
    with Session():
        import_brep(folder / "geometry.brep")
        ents = match.match_entities(man)
        curves = [t for _, t in gmsh.model.getEntities(1)]
        kinds = [gmsh.model.getType(1, t) for t in curves]
        down = match.downward(1, curves)
        derivatives = match.end_derivatives(curves)
    rows = []
    for t, kind, ends, d in zip(curves, kinds, down, derivatives):
        edge = ents.tag_edge[t]
        rows.append((kind, match._chord(man, edge, tuple(ents.tag_vertex[v] for v in ends)), match._unit_ends(d)))
    return rows


def _degrees(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def test_every_line_of_a_repaired_model_takes_its_chord_and_it_points_as_gmsh_says(tmp_path):
    rows = _chords_and_derivatives(_repaired(tmp_path, FIXTURES / "double_bottom_dirty.json"))
    lines = [r for r in rows if r[0] == "Line"]
    assert len(lines) > 500 and all(chord is not None for _, chord, _ in lines)
    assert all(chord is None for kind, chord, _ in rows if kind == "Circle")  # the openings' arcs
    worst = max(max(_degrees(c[0], d[0]), _degrees(c[1], d[1])) for _, c, d in lines)
    assert worst < 1e-4


def test_a_reference_models_chords_point_as_gmsh_says(tmp_path):
    rows = _chords_and_derivatives(_repaired(tmp_path, reference_file("G1")))
    taken = [(c, d) for _, c, d in rows if c is not None and d is not None]
    assert len(taken) >= 0.95 * sum(1 for kind, _, _ in rows if kind == "Line")
    assert max(max(_degrees(c[0], d[0]), _degrees(c[1], d[1])) for c, d in taken) < 1e-4


def test_an_edge_bent_beyond_the_rounding_is_not_taken_for_its_chord():
    from mesher.manifest import EdgeEntry, VertexEntry

    class manifest:  # what _chord reads of a manifest: one edge of 100 mm and its two vertices
        def __init__(self, midpoint):
            self._edge = EdgeEntry(1, [], [], 100.0, midpoint)
            self._vertices = [VertexEntry(1, [0.0, 0.0, 0.0]), VertexEntry(2, [100.0, 0.0, 0.0])]

        def edge(self, i):
            return self._edge

        def vertex(self, i):
            return self._vertices[i - 1]

    assert match._chord(manifest([50.0, 1e-6, 0.0]), 1, (1, 2)) is not None  # within the rounding
    assert match._chord(manifest([50.0, 1e-3, 0.0]), 1, (1, 2)) is None  # a real bow
