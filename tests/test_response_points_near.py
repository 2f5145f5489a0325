"""Response points land on the nearest planar plate within the tolerance, found among
the plates whose boxes hold them (a `BoxIndex` built once) rather than by testing every
plate for every point (issue 10 item 4): the same places as testing every plate."""
from __future__ import annotations

import numpy as np

from conftest import square_panel


class _TestingEveryBox:
    def __init__(self, lows, highs):
        self.lows, self.highs = np.asarray(lows), np.asarray(highs)

    def near(self, lo, hi):
        return np.flatnonzero(np.all(self.highs >= lo, axis=1) & np.all(self.lows <= hi, axis=1))


def test_points_land_where_testing_every_plate_lands_them(tmp_path, monkeypatch):
    import json

    from shipcad.api import load
    from shipcad.repair import box_index, pipeline

    rng = np.random.default_rng(7)
    doc = square_panel()
    points = [[float(x), float(y), float(z)] for x, y, z in zip(rng.uniform(0, 2000, 200), rng.uniform(0, 1000, 200),
                                                               rng.choice([0.0, 1.5, -1.9], 200))]  # on and just off the deck
    points += [[float(x), 500.0 + float(dy), float(z)] for x, dy, z in zip(rng.uniform(0, 2000, 100), rng.choice([0.0, 1.2, -1.8], 100),
                                                                           rng.uniform(-400, 0, 100))]  # the web
    points += [[0.0, 0.0, 0.0], [2000.0, 1000.0, 1.0], [1000.0, 500.0, -1.0]]  # corners, where the web meets the deck
    doc["response_points"] = [{"id": k + 1, "xyz": p} for k, p in enumerate(points)]
    path = tmp_path / "panel.json"
    path.write_text(json.dumps(doc))
    model, _ = load(path)

    def landed():
        near = pipeline._PlatesNear(model)
        return [pipeline._land_on_structure(model, np.array(model.response_points[i].xyz), near)
                for i in sorted(model.response_points)]

    with_index = landed()
    monkeypatch.setattr(box_index, "BoxIndex", _TestingEveryBox)
    every_plate = landed()
    assert all(np.array_equal(a, b) for a, b in zip(with_index, every_plate))
    moved = sum(not np.array_equal(a, np.array(model.response_points[i].xyz))
                for a, i in zip(with_index, sorted(model.response_points)))
    assert 0 < moved < len(points), "some points land on a plate, some lie on one already"
