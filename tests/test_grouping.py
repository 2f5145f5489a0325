"""rows_by_key: one sort gives what a scan per key gives, in the same order; elements turned
about their face's normal (`build.orient`, and `extract.normals_at`, which asks gmsh for them)."""
import numpy as np

from mesher.build import orient
from mesher.grouping import rows_by_key


def test_rows_by_key_matches_a_scan_per_key():
    rng = np.random.default_rng(7)
    keys = rng.integers(0, 50, size=2000)
    grouped = list(rows_by_key(keys))
    assert [k for k, _ in grouped] == np.unique(keys).tolist()
    for k, rows in grouped:
        assert rows.tolist() == np.flatnonzero(keys == k).tolist()
    assert list(rows_by_key(np.zeros(0, dtype=np.int64))) == []


def test_orient_turns_each_face_s_elements_to_its_own_normal():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], dtype=float)
    conn = np.array([[0, 1, 2, 3], [1, 4, 5, 2], [0, 1, 2, 3]])
    faces = np.array([5, 2, 2])
    up = {5: (0, 0, 1), 2: (0, 0, -1)}
    orient(nodes, conn, faces, lambda f, points: np.tile(up[f], (len(points), 1)))
    assert conn.tolist() == [[0, 1, 2, 3], [2, 5, 4, 1], [3, 2, 1, 0]]


def _points_on(face_tag: int, rng, count: int = 12) -> np.ndarray:
    """Points on a gmsh face, at random (u, v) within its parameter bounds."""
    import gmsh

    low, high = gmsh.model.getParametrizationBounds(2, face_tag)
    uv = np.column_stack([rng.uniform(low[0], high[0], count), rng.uniform(low[1], high[1], count)])
    return np.asarray(gmsh.model.getValue(2, face_tag, uv.ravel().tolist()), dtype=float).reshape(-1, 3)


def test_normals_at_asks_a_plane_once_and_gives_the_bits_asking_at_every_point_gives(repaired):
    """`extract.normals_at`, which the element turning of every mesh uses: a plane's normal
    asked once, at (0, 0), against gmsh's normal at each point, bit for bit, on every face
    of a deck panel, a double bottom and a warped patch (whose warped faces are asked at
    every point, and must be)."""
    import gmsh

    from mesher.engines.gmsh.extract import face_normals, normals_at
    from mesher.engines.gmsh.session import Session, import_brep

    rng = np.random.default_rng(11)
    kinds: dict[str, int] = {}
    for name in ("deck_panel", "double_bottom_dirty", "warped_patch"):
        with Session():
            import_brep(repaired(name) / "geometry.brep")
            for _, tag in gmsh.model.getEntities(2):
                kind = gmsh.model.getType(2, tag)
                kinds[kind] = kinds.get(kind, 0) + 1
                points = _points_on(tag, rng)
                expected = face_normals(tag, points)
                got = normals_at(tag, points)
                assert got.shape == expected.shape == (len(points), 3)
                assert got.tobytes() == np.ascontiguousarray(expected).tobytes(), (name, tag, kind)
    assert kinds.get("Plane", 0) > 100 and sum(n for k, n in kinds.items() if k != "Plane") > 0, kinds
