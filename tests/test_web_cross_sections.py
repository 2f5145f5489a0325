"""Elements across each web from a mesh alone (metrics.webs), as `shipcad score` counts
them: on webs built by hand whose answer is known, against a plain per-element
reference count, and against the product's own count (report.json) on real runs."""
from __future__ import annotations

import json

import meshio
import numpy as np
import pytest

from conftest import FIXTURES, reference_file
from metrics import WebSelection, score_mesh, web_cross_sections
from metrics.webs import cross_section_counts, web_axes
from shipcad.cli import main


def _sheet(corners, rows, columns, skip=()):
    """Quads of a bilinear sheet on four corners (c0-c1 the length side), `rows` x
    `columns`, leaving out the (row, column) cells in `skip`."""
    c = np.asarray(corners, dtype=float)
    s, t = np.meshgrid(np.linspace(0, 1, columns + 1), np.linspace(0, 1, rows + 1))
    pts = ((1 - s) * (1 - t))[..., None] * c[0] + (s * (1 - t))[..., None] * c[1] + \
        (s * t)[..., None] * c[2] + ((1 - s) * t)[..., None] * c[3]
    nodes = pts.reshape(-1, 3)
    index = np.arange(len(nodes)).reshape(rows + 1, columns + 1)
    quads = [[index[r, k], index[r, k + 1], index[r + 1, k + 1], index[r + 1, k]]
             for r in range(rows) for k in range(columns) if (r, k) not in skip]
    return nodes, np.array(quads, dtype=np.int64)


def _count(nodes, quads, trias=None):
    trias = np.zeros((0, 3), np.int64) if trias is None else trias
    return web_cross_sections(nodes, quads, trias, np.zeros(len(quads), np.int64), np.zeros(len(trias), np.int64))


def _rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q


RECTANGLE = [(0, 0, 0), (2400, 0, 0), (2400, 0, 400), (0, 0, 400)]


def test_a_rectangular_web_four_across_in_any_position_and_element_order():
    nodes, quads = _sheet(RECTANGLE, 4, 24)
    assert _count(nodes, quads)["histogram"] == {"4": 9}
    rotated = nodes @ _rotation(3).T + [1e4, -3e3, 500]
    order = np.random.default_rng(5).permutation(len(quads))
    cs = _count(rotated, np.roll(quads[order], 1, axis=1))
    assert cs["histogram"] == {"4": 9} and cs["webs_exact_everywhere"] == 1 and cs["per_web"] == {0: [4] * 9}


def test_a_skewed_web_counts_its_rows_and_six_rows_stay_six():
    """A parallelogram web whose ends lean 20 degrees: a line square to its length crosses
    the slanted transverse edges, passing from an element to its neighbour in the same
    row; the rows are still 4 (counting elements crossed gives 5 or 6).
    Rows stacked across the height are counted however the edges lean."""
    lean = 400 * np.tan(np.radians(20))
    skewed = [(0, 0, 0), (2400, 0, 0), (2400 + lean, 0, 400), (lean, 0, 400)]
    nodes, quads = _sheet(skewed, 4, 24)
    crossed = []
    centre, length, height = web_axes(nodes, [quads])
    for k in range(1, 10):  # elements crossed, as first counted
        at = (nodes - centre) @ length
        u = at[quads]
        x = u.min() + (u.max() - u.min()) * k / 10
        crossed.append(int(np.count_nonzero((u.min(axis=1) < x) & (u.max(axis=1) > x))))
    assert min(crossed) >= 5
    assert _count(nodes, quads)["histogram"] == {"4": 9}
    nodes, quads = _sheet(skewed, 6, 24)
    assert _count(nodes, quads)["histogram"] == {"6": 9}


def test_two_rows_in_one_strip_make_five_and_a_web_taller_than_long_is_still_measured_across_its_height():
    nodes, quads = _sheet(RECTANGLE, 5, 24)
    assert _count(nodes, quads)["histogram"] == {"5": 9}
    # 300 long, 400 high: the two long parallel sides decide, not which extent is larger
    nodes, quads = _sheet([(0, 0, 0), (300, 0, 0), (300, 0, 400), (0, 0, 400)], 4, 3)
    length = web_axes(nodes, [quads])[1]
    assert abs(abs(length[2]) - 1) < 1e-12  # along z: the longest straight side (two of 400)
    # ... which here is the height of the strips: a plain rectangle cannot tell; the count says 3 across
    assert _count(nodes, quads)["histogram"] == {"3": 9}


@pytest.mark.parametrize("seed", range(3))
def test_a_tapered_bracket_is_measured_from_its_wall_to_its_toe(seed):
    """A trapezoid bracket 350 long, 230 high at its wall and 120 at its toe: its slanted
    side (367) is its longest, the wall and toe are its pair of opposite sides, and
    since they are shorter than the 350 between them they are its ends: the length runs
    from wall to toe (as the repair lays a bracket's strips) and the height is along
    the wall, whatever the bracket's place and element order."""
    nodes, quads = _sheet([(0, 0, 0), (0, 0, 230), (350, 0, 120), (350, 0, 0)], 4, 4)
    rotation = _rotation(seed)
    moved = nodes @ rotation.T + [500, 200, -100]
    order = np.random.default_rng(seed).permutation(len(quads))
    _, length, height = web_axes(moved, [quads[order]])
    assert abs(abs(length @ rotation[:, 0]) - 1) < 1e-9 and abs(abs(height @ rotation[:, 2]) - 1) < 1e-9
    # a pair longer than their distance apart is the web's length (a web with slanted ends)
    wide, wquads = _sheet([(0, 0, 0), (900, 0, 0), (700, 0, 350), (200, 0, 350)], 4, 4)
    assert abs(abs(web_axes(wide, [wquads])[1][0]) - 1) < 1e-9  # base and top, 350 apart: along x
    # lines across the height pass slanted mesh columns and the slanted side: more and fewer than 4
    axes = web_axes(moved, [quads[order]])
    assert cross_section_counts(moved, [quads[order]], *axes) == _reference_counts(moved, list(quads), axes)


def test_a_notched_strip_does_not_tilt_the_line():
    """G1's web 100: a notch in the first strip moved its centroid and tilted the old
    height line by 25 degrees, counting 5-6 where the mesh is 4 across."""
    nodes, quads = _sheet([(0, 0, 0), (3000, 0, 0), (3000, 0, 400), (0, 0, 400)], 4, 30,
                          skip={(0, k) for k in range(8)})
    cs = _count(nodes, quads)
    assert cs["histogram"] == {"4": 7, "3": 2}, cs  # 3 across where the notch is: the line is shorter there


def test_lines_through_an_opening_are_left_out():
    skip = {(r, k) for r in (1, 2) for k in (10, 11, 12, 13)}  # x 1000-1400: position 5 (x = 1200)
    nodes, quads = _sheet(RECTANGLE, 4, 24, skip=skip)
    cs = _count(nodes, quads)
    assert cs["cross_sections"] == 8 and cs["exact"] == 8


def test_triangles_count_as_elements_crossed():
    nodes, quads = _sheet(RECTANGLE, 4, 24)
    split = quads[:24]  # the bottom row, each quad cut along a diagonal
    trias = np.concatenate([split[:, [0, 1, 2]], split[:, [0, 2, 3]]])
    cs = _count(nodes, quads[24:], trias)
    assert cs["histogram"] == {"5": 9}  # 2 triangles + 3 quads along every line


def _reference_counts(nodes, elements, axes, per_web=9):
    """The count as first written in mesher.checks, element by element, edge by edge, with
    rows: a transverse edge crossed (closer to the height than to the length) joins the
    two elements that share it into one row."""
    centre, length, height = axes
    u_all = [(nodes[e] - centre) @ length for e in elements]
    u0, u1 = min(u.min() for u in u_all), max(u.max() for u in u_all)
    counts = []
    for k in range(1, per_web + 1):
        at = u0 + (u1 - u0) * k / (per_web + 1) + 1e-7 * (u1 - u0)
        intervals, steep = [], 0
        for e, u in zip(elements, u_all):
            if not (u.min() < at < u.max()):
                continue
            p = nodes[e] - centre
            vs, crossed_steep = [], 0
            for i in range(len(e)):
                a, b = i, (i + 1) % len(e)
                if (u[a] - at) * (u[b] - at) < 0:
                    q = p[a] + (at - u[a]) / (u[b] - u[a]) * (p[b] - p[a])
                    vs.append(float(q @ height))
                    if abs(float((p[b] - p[a]) @ height)) > abs(u[b] - u[a]):
                        crossed_steep += 1
                elif u[a] == at:
                    vs.append(float(p[a] @ height))
            if len(vs) >= 2:
                intervals.append((min(vs), max(vs)))
                steep += crossed_steep
        if not intervals:
            continue
        intervals.sort()
        reach, gap = intervals[0][1], max(1e-3, 1e-6 * (u1 - u0))
        if any(a > reach + gap or (reach := max(reach, b)) is None for a, b in intervals[1:]):
            continue
        counts.append(len(intervals) - steep // 2)
    return counts


@pytest.mark.parametrize("seed", range(6))
def test_the_vectorised_count_equals_the_element_by_element_reference(seed):
    rng = np.random.default_rng(seed)
    nodes, quads = _sheet(RECTANGLE, 4 + seed % 3, 20 + seed)
    inner = np.ones(len(nodes), bool)
    inner[[0, 20 + seed, len(nodes) - 1, len(nodes) - 21 - seed]] = False
    nodes = nodes + np.where(inner[:, None], rng.normal(0, 12, nodes.shape) * [1, 0, 1], 0)  # jiggled, still planar
    keep = rng.random(len(quads)) > 0.05  # a few holes
    quads = quads[keep]
    axes = web_axes(nodes, [quads])
    assert cross_section_counts(nodes, [quads], *axes) == _reference_counts(nodes, list(quads), axes)


@pytest.mark.parametrize("seed", range(6))
def test_counts_for_several_bands_at_once_are_each_counted_alone(seed):
    """`cross_section_counts_each` works the lines out once for several sets of excluded
    elements (the score's: none, and the openings' bands): each set's counts are those
    `cross_section_counts` gives it alone, quads and triangles, a block left empty too."""
    from metrics.webs import cross_section_counts_each

    rng = np.random.default_rng(seed)
    nodes, quads = _sheet(RECTANGLE, 4 + seed % 3, 20 + seed, skip={(1, 5), (2, 5), (2, 6)})
    split = quads[: 2 * seed + 2]
    trias = np.concatenate([split[:, [0, 1, 2]], split[:, [0, 2, 3]]])
    quads = quads[2 * seed + 2:]
    blocks = [quads, trias] if seed % 3 else [quads, trias[:0]]
    axes = web_axes(nodes, [b for b in blocks if len(b)])
    sets = [None] + [[rng.random(len(b)) < share for b in blocks] for share in (0.02, 0.1, 0.5, 1.0)]
    sets.append([np.zeros(len(b), bool) for b in blocks])
    together = cross_section_counts_each(nodes, blocks, *axes, 9, sets)
    alone = [cross_section_counts(nodes, blocks, *axes, per_web=9, excluded=x) for x in sets]
    assert together == alone
    assert together[0] and together[-1] == together[0] and together[4] == []


def test_the_loops_of_a_webs_free_edges_are_the_union_finds():
    """`mesher.stage._loops` in arrays: the same node sets in the same order as a union-find
    of the edges one at a time (random graphs, repeated and looping edges, long cycles)."""
    from mesher.stage import _loops

    def one_at_a_time(edges):
        parent = {}

        def find(a):
            parent.setdefault(a, a)
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        for a, b in edges.tolist():
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
        pieces = {}
        for a in sorted(parent):
            pieces.setdefault(find(a), []).append(a)
        return [np.array(n, dtype=np.int64) for _, n in sorted(pieces.items())]

    rng = np.random.default_rng(5)
    cases = [rng.integers(0, int(rng.integers(1, 60)), size=(int(rng.integers(0, 80)), 2)) * int(rng.choice([1, 7, 10**6]))
             for _ in range(1500)]
    for length in (3, 50, 5000):
        cycle = np.column_stack([np.arange(length), (np.arange(length) + 1) % length])
        cases.append(cycle[rng.permutation(length)] + 10 * length)
    for edges in cases:
        got, want = _loops(edges), one_at_a_time(edges)
        assert len(got) == len(want)
        for g, w in zip(got, want):
            assert g.dtype == np.int64 and np.array_equal(g, w)


# ------------------------------------------------------------------ the files of real runs
def _cross_sections_from_files(capsys, folder, fmt):
    capsys.readouterr()
    code = main(["score", str(folder / f"mesh.{fmt}"), "--manifest", str(folder / "manifest.json"), "--json"])
    assert code == 0, capsys.readouterr().err
    cs = json.loads(capsys.readouterr().out)["web_cross_sections"]
    assert cs["source"].startswith("manifest ")
    return {k: v for k, v in cs.items() if k not in ("per_web", "source", "not_checked")}


def _assert_product_count_equals_the_mesh_only_count(capsys, folder):
    product = json.loads((folder / "report.json").read_text())["scores"]["web_cross_sections"]
    assert product["cross_sections"] > 0
    for fmt in ("msh", "vtu", "inp"):  # the Nastran deck groups shells by thickness: no webs in it
        assert _cross_sections_from_files(capsys, folder, fmt) == product, fmt


@pytest.fixture(scope="module")
def g1_run(tmp_path_factory):
    source = reference_file("G1")
    out = tmp_path_factory.mktemp("g1") / "run"
    assert main(["run", str(source), "-o", str(out), "-q"]) in (0, 3)
    return out


def test_shipcad_score_counts_g1_webs_as_the_product_does(g1_run, capsys):
    _assert_product_count_equals_the_mesh_only_count(capsys, g1_run)


@pytest.fixture(scope="module")
def double_bottom_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("double_bottom") / "run"
    assert main(["run", str(FIXTURES / "double_bottom.json"), "-o", str(out), "-q"]) in (0, 3)
    return out


def test_shipcad_score_counts_the_double_bottom_webs_as_the_product_does(double_bottom_run, capsys):
    _assert_product_count_equals_the_mesh_only_count(capsys, double_bottom_run)


def test_the_summary_says_where_the_webs_came_from(double_bottom_run, capsys):
    capsys.readouterr()
    assert main(["score", str(double_bottom_run / "mesh.msh")]) == 0
    assert "give --manifest or --webs" in capsys.readouterr().out
    assert main(["score", str(double_bottom_run / "mesh.msh"), "--manifest",
                 str(double_bottom_run / "manifest.json")]) == 0
    text = capsys.readouterr().out
    assert "webs from" in text and "manifest" in text and "web cross-sections 4 across" in text


# ------------------------------------------------------------------ where the webs come from
def _two_webs_mesh(names):
    """Two 4-across webs and a deck plate, in gmsh physical groups named `names`."""
    web_a, quads_a = _sheet(RECTANGLE, 4, 24)
    web_b, quads_b = _sheet(RECTANGLE, 5, 24)
    deck, quads_d = _sheet([(0, 0, 0), (2400, 0, 0), (2400, 1000, 0), (0, 1000, 0)], 4, 8)
    web_b = web_b + [0, 1000, 0]
    nodes = np.concatenate([web_a, web_b, deck])
    off_b, off_d = len(web_a), len(web_a) + len(web_b)
    quads = np.concatenate([quads_a, quads_b + off_b, quads_d + off_d])
    tags = np.repeat([1, 2, 3], [len(quads_a), len(quads_b), len(quads_d)])
    field_data = {name: np.array([tag, 2]) for tag, name in zip((1, 2, 3), names)}
    return meshio.Mesh(nodes, [("quad", quads)], cell_data={"gmsh:physical": [tags], "gmsh:geometrical": [tags]},
                       field_data=field_data)


def test_groups_named_web_are_webs_without_being_told():
    cs = score_mesh(_two_webs_mesh(["web:1", "WEB_2", "deck"]))["web_cross_sections"]
    assert cs["source"] == "group names starting with 'web'"
    assert cs["per_web"] == {"WEB_2": [5] * 9, "web:1": [4] * 9}


def test_a_manifest_mapping_joins_the_plates_of_one_web_and_names_it():
    mesh = _two_webs_mesh(["plate:11", "plate:12", "plate:13"])
    cs = score_mesh(mesh, webs=WebSelection(groups={"plate:11": 7, "plate:12": 8}, source="m"))["web_cross_sections"]
    assert cs["per_web"] == {7: [4] * 9, 8: [5] * 9} and cs["webs_exact_everywhere"] == 1
    listed = score_mesh(mesh, webs=WebSelection(names=("12",)))["web_cross_sections"]
    assert listed["per_web"] == {"plate:12": [5] * 9}
    none = score_mesh(mesh)["web_cross_sections"]
    assert none["webs"] == 0 and "give --manifest or --webs" in none["source"]


def test_bad_web_arguments_are_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "mesh.msh"
    meshio.write(path, _two_webs_mesh(["plate:11", "plate:12", "plate:13"]), file_format="gmsh22")  # msh 2.2 keeps the physical tags
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"faces": [{"index": 4, "role": "web_strip", "web": {"web": "x"}}]}))
    for args, words in (
        (["--manifest", str(manifest)], "face 4: web.web"),
        (["--manifest", str(tmp_path / "none.json")], "cannot read it"),
        (["--manifest", str(manifest), "--webs", "11"], "not both"),
        (["--elements-across", "0"], "--elements-across 0"),
    ):
        capsys.readouterr()
        assert main(["score", str(path), *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err and "Traceback" not in err, err
    capsys.readouterr()
    assert main(["score", str(path), "--webs", "11,12", "--json"]) == 0
    cs = json.loads(capsys.readouterr().out)["web_cross_sections"]
    assert cs["per_web"] == {"plate:11": [4] * 9, "plate:12": [5] * 9} and cs["source"] == "--webs"
