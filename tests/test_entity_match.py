"""gmsh's entities matched to the manifest's without scipy (`match._nearest_within`):
the same nearest rows as comparing every pair, for clouds with near neighbours, ties,
points out of reach and coordinates far from the origin."""
from __future__ import annotations

import numpy as np
import pytest

from mesher.backends import EntityMatchError
from mesher.engines.gmsh import match


def brute_force(a: np.ndarray, b: np.ndarray, tol: float):
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    idx = np.argmin(d, axis=1)
    best = d[np.arange(len(a)), idx]
    return np.where(best <= tol, idx, -1), np.where(best <= tol, best, np.inf)


@pytest.mark.parametrize("seed", range(6))
def test_the_nearest_within_reach_is_the_one_every_pair_gives(seed):
    rng = np.random.default_rng(seed)
    scale = [1.0, 1e3, 1e5][seed % 3]
    b = rng.uniform(-scale, scale, size=(400, 3))
    tol = 0.05 * scale / 10
    a = np.concatenate([b[rng.permutation(len(b))[:300]] + rng.normal(0, tol / 4, size=(300, 3)),  # near ones
                        rng.uniform(-scale, scale, size=(50, 3)),  # mostly out of reach
                        b[:5] + np.array([tol * 0.999, 0, 0])])  # at the edge of reach
    idx, dist = match._nearest_within(a, b, tol)
    want_idx, want_dist = brute_force(a, b, tol)
    assert np.array_equal(idx, want_idx)
    assert np.allclose(dist[idx >= 0], want_dist[idx >= 0], rtol=0, atol=1e-12 * scale)


def test_a_tie_goes_to_the_first_row_and_an_empty_side_matches_nothing():
    b = np.array([[1.0, 0, 0], [-1.0, 0, 0], [5.0, 5, 5]])
    idx, dist = match._nearest_within(np.zeros((1, 3)), b, 1.5)
    assert idx.tolist() == [0] and dist.tolist() == [1.0]
    idx, dist = match._nearest_within(np.zeros((2, 3)), np.zeros((0, 3)), 1.0)
    assert idx.tolist() == [-1, -1] and np.isinf(dist).all()


def test_points_out_of_reach_are_named_with_their_nearest():
    pts = np.array([[0.0, 0, 0], [10.0, 0, 0], [0, 10.0, 0]])
    got = pts[[1, 0, 2]].copy()  # gmsh's order differs: matched by position
    assert match.match_points("vertex", [1, 2, 3], got, pts, 0.01) == ({1: 2, 2: 1, 3: 3}, 2)
    got[1] = [0.5, 0, 0]  # gmsh vertex 2 is 0.5 from manifest vertex 1, its nearest
    with pytest.raises(EntityMatchError, match=r"gmsh vertex 2 at \[0\.5, 0\.0, 0\.0\] matches no manifest vertex "
                                               r"\(nearest: vertex 1 at 0\.5 > 0\.01\); 1 unmatched"):
        match.match_points("vertex", [1, 2, 3], got, pts, 0.01)


def test_straight_edges_take_their_chord_as_tangent_and_curved_ones_gmsh_s(tmp_path):
    """`read_topology(ents, manifest)`: a straight edge's end tangents are its chord's
    direction, the same as gmsh's derivative there; an arc's (deck_panel's round holes)
    are gmsh's own, the same as without the manifest."""
    from pathlib import Path

    from mesher import manifest as manifest_mod
    from mesher.engines.gmsh.session import Session, import_brep
    from shipcad.api import repair_file

    repair_file(Path(__file__).resolve().parents[1] / "fixtures" / "deck_panel.json", tmp_path, force=True)
    man = manifest_mod.read(tmp_path / "manifest.json")
    with Session():
        import_brep(tmp_path / "geometry.brep")
        ents = match.match_entities(man)
        plain, with_chords = match.read_topology(ents), match.read_topology(ents, man)
    straight = [e for e in plain.edge_tangents if match._chord(man, e, plain.edge_vertices[e]) is not None]
    curved = [e for e in plain.edge_tangents if e not in set(straight)]
    assert straight and curved
    for e in straight:
        for mine, gmsh_s in zip(with_chords.edge_tangents[e], plain.edge_tangents[e]):
            assert float(mine @ gmsh_s) > 1 - 1e-12
    for e in curved:
        a, b = plain.edge_tangents[e], with_chords.edge_tangents[e]
        assert (a is None and b is None) or all(np.array_equal(x, y) for x, y in zip(a, b))
    assert with_chords.edge_vertices == plain.edge_vertices and with_chords.face_edges == plain.face_edges


def test_the_direct_queries_give_what_gmsh_s_module_gives(repaired):
    """`curve_midpoints`, `point_positions`, `end_derivatives` and `downward` call gmsh's C
    library as its Python module does: the same numbers, bit for bit, on a BREP with lines
    and arcs."""
    import gmsh

    from mesher.engines.gmsh.session import Session, import_brep

    folder = repaired("deck_panel")
    with Session(1):
        import_brep(folder / "geometry.brep")
        curves = [t for _, t in gmsh.model.getEntities(1)]
        points = [t for _, t in gmsh.model.getEntities(0)]
        surfaces = [t for _, t in gmsh.model.getEntities(2)]
        middles, ends = [], []
        for t in curves:
            lo, hi = gmsh.model.getParametrizationBounds(1, t)
            middles.append(gmsh.model.getValue(1, t, [0.5 * (lo[0] + hi[0])]))
            ends.append(np.asarray(gmsh.model.getDerivative(1, t, [lo[0], hi[0]])).reshape(2, 3))
        assert np.array_equal(match.curve_midpoints(curves), np.array(middles))
        assert np.array_equal(match.end_derivatives(curves), np.array(ends))
        assert np.array_equal(match.point_positions(points), np.array([gmsh.model.getValue(0, t, []) for t in points]))
        for dim, tags in ((1, curves), (2, surfaces)):
            assert match.downward(dim, tags) == [[int(v) for v in gmsh.model.getAdjacencies(dim, t)[1]] for t in tags]
        with pytest.raises(Exception):
            match.curve_midpoints([max(curves) + 1000])


def test_the_import_without_its_list_reads_what_gmsh_s_module_reads(repaired, tmp_path):
    """`session.import_shapes` makes the C call `gmsh.model.occ.importShapes` makes and
    drops the (dim, tag) list it returns: the same entities, tags and bounding boxes on
    a BREP with lines, arcs and warped faces; a file gmsh refuses raises gmsh's error as
    the module's call does."""
    import gmsh

    from mesher.engines.gmsh.session import Session, import_shapes

    def read(brep, ours: bool):
        gmsh.model.add("read")
        if ours:
            import_shapes(brep)
        else:
            gmsh.model.occ.importShapes(str(brep), highestDimOnly=False)
        gmsh.model.occ.synchronize()
        entities = gmsh.model.getEntities()
        boxes = [gmsh.model.getBoundingBox(d, t) for d, t in entities]
        gmsh.model.remove()
        return entities, boxes

    with Session(1):  # healing off, as every reading of ours
        for fixture in ("deck_panel", "warped_patch"):
            brep = repaired(fixture) / "geometry.brep"
            ours, theirs = read(brep, True), read(brep, False)
            assert ours == theirs and len(ours[0]) > 10
        bad = tmp_path / "missing.brep"  # what gmsh's reader refuses (an unreadable text reads as nothing)
        with pytest.raises(Exception) as module_error:
            gmsh.model.occ.importShapes(str(bad), highestDimOnly=False)
        with pytest.raises(Exception) as our_error:
            import_shapes(bad)
        assert str(our_error.value) == str(module_error.value) != ""


@pytest.mark.parametrize("name", ["deck_panel", "double_bottom_dirty", "W1"])
def test_faces_known_from_the_edges_read_in_the_text_are_those_the_centres_give(name, repaired, monkeypatch, tmp_path):
    """With each face's edges as the geometry check read them in the BREP's text,
    `match_entities` knows gmsh's faces without a centre of mass each: the same faces
    and topology as the centres give. Where the text's edges disagree with gmsh's (two
    faces' swapped) or cannot tell two faces apart, the centres decide, as before."""
    import gmsh

    from mesher import manifest as manifest_mod
    from mesher.brep_text import read_numbering, read_text
    from mesher.engines.gmsh.session import Session, import_brep

    if name == "W1":  # a reference model: faces with edges inside them
        from conftest import REFERENCE
        from shipcad.api import repair_file

        if not (REFERENCE / "W1.json").exists():
            pytest.skip("../shared/reference is absent")
        folder = tmp_path / "W1"
        repair_file(REFERENCE / "W1.json", folder, force=True)
    else:
        folder = repaired(name)
    brep = folder / "geometry.brep"
    man = manifest_mod.read(folder / "manifest.json")
    read = read_numbering(read_text(brep), brep.name).face_edges
    centres = []
    with Session(1):
        import_brep(brep)
        by_centres = match.match_entities(man)
        real = gmsh.model.occ.getCenterOfMass
        monkeypatch.setattr(gmsh.model.occ, "getCenterOfMass", lambda dim, tag: centres.append(tag) or real(dim, tag))
        by_edges = match.match_entities(man, read)
        assert centres == [] and by_edges.face_boundaries
        assert by_edges.tag_face == by_centres.tag_face and by_edges.face_tag == by_centres.face_tag
        mine, theirs = match.read_topology(by_edges, man), match.read_topology(by_centres, man)
        assert mine.face_edges == theirs.face_edges and mine.edge_vertices == theirs.edge_vertices
        faces = [t for _, t in gmsh.model.getEntities(2)]
        boundaries = match.downward(2, faces)
        swapped = dict(read)
        swapped[1], swapped[2] = read[2], read[1]
        twins = dict(read)
        twins[2] = list(read[1])
        for text in (swapped, twins):
            assert not match.faces_in_text_order(faces, boundaries, text, by_centres.tag_edge, man)
            centres.clear()
            again = match.match_entities(man, text)
            assert len(centres) == len(faces) and not again.face_boundaries
            assert again.tag_face == by_centres.tag_face
    if name == "W1":
        assert any(f.embedded_edges for f in man.faces)  # the text's edges hold a face's inner ones too
