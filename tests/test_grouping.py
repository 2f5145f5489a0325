"""rows_by_key: one sort gives what a scan per key gives, in the same order."""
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
