"""docs/report.md explains every key of report.json and repair-report.json (issue 13
item 5): real reports (fixtures, and G1 where ../shared/reference is) are walked key by
key, and a key the page does not list fails; every measure `metrics.measures` declares
is on the page with its formula and its source, and `shipcad score` and the run's
summary use the same names."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from metrics.measures import PAPER, WORST

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "report.md"
G1 = ROOT.parent / "shared" / "reference" / "G1.json"
SECTIONS = ("report.json", "repair-report.json")


def _tables(text: str) -> dict[str, list[list[str]]]:
    """Each `## heading`'s table rows (cells stripped), header and rule rows left out."""
    out: dict[str, list[list[str]]] = {}
    heading = None
    for line in text.splitlines():
        if line.startswith("## "):
            heading = line[3:].strip()
            out.setdefault(heading, [])
        elif heading and line.startswith("| `"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            out[heading].append(cells)
    return out


def _tokens(key: str) -> list[str]:
    """A documented key's parts: split at dots, except a dot before a digit (`sicn_below_0.3`)."""
    return re.split(r"\.(?!\d)", key)


def _documented() -> dict[str, list[tuple[list[str], str]]]:
    tables = _tables(DOC.read_text(encoding="utf-8"))
    out = {}
    for section in SECTIONS:
        rows = tables.get(section)
        assert rows, f"docs/report.md has no table under '## {section}'"
        out[section] = [(_tokens(cells[0].strip("`")), cells[1]) for cells in rows]
    return out


def _fits(pattern: list[str], path: list[str]) -> bool:
    return len(pattern) == len(path) and all(p == s or (p.startswith("<") and p.endswith(">"))
                                             for p, s in zip(pattern, path))


def _is_documented(path: list[str], section: str, docs, depth: int = 0) -> bool:
    """Whether a key path is a row of `section`, directly or through a row
    ``x.*  same keys as `y.*` `` (or ``same keys as `repair-report.json` ``)."""
    for pattern, meaning in docs[section]:
        if pattern[-1] != "*":
            if _fits(pattern, path):
                return True
            continue
        head = pattern[:-1]
        alias = re.search(r"same keys as `([^`]+)`", meaning)
        if alias is None or len(path) <= len(head) or not _fits(head, path[:len(head)]) or depth > 5:
            continue
        rest = path[len(head):]
        target = alias.group(1)
        if target in SECTIONS:
            if _is_documented(rest, target, docs, depth + 1):
                return True
        elif _is_documented(_tokens(target)[:-1] + rest, section, docs, depth + 1):
            return True
    return False


def _key_paths(value, path=()):
    """Every key of a JSON document (containers too), a list's items as `[]`."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield [*path, key]
            yield from _key_paths(item, (*path, key))
    elif isinstance(value, list):
        for item in value:
            yield from _key_paths(item, (*path, "[]"))


def _undocumented(document: dict, section: str) -> list[str]:
    docs = _documented()
    missing = {".".join(p) for p in _key_paths(document) if not _is_documented(p, section, docs)}
    return sorted(missing)


def _run(source: Path, out: Path, *options: str) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-m", "shipcad", "run", str(source), "-o", str(out), "-q", *options],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 3), done.stderr
    return done


@pytest.fixture(scope="module")
def fixture_runs(tmp_path_factory) -> dict[str, Path]:
    """The clean deck panel, and the dirty one (fixes, duplicates) with the flag forced
    (--tau-min 100: the full-quad mesh and its scores too)."""
    base = tmp_path_factory.mktemp("reports")
    _run(ROOT / "fixtures" / "deck_panel.json", base / "clean")
    _run(ROOT / "fixtures" / "deck_panel_dirty.json", base / "dirty", "--tau-min", "100")
    return {"clean": base / "clean", "dirty": base / "dirty"}


def _check_folder(folder: Path) -> None:
    report = json.loads((folder / "report.json").read_text())
    repair = json.loads((folder / "repair-report.json").read_text())
    assert report["repair"] == repair
    assert _undocumented(report, "report.json") == []
    assert _undocumented(repair, "repair-report.json") == []


@pytest.mark.parametrize("name", ["clean", "dirty"])
def test_every_key_of_a_fixture_run_is_documented(fixture_runs, name):
    folder = fixture_runs[name]
    if name == "dirty":  # the optional sections are there to be walked
        report = json.loads((folder / "report.json").read_text())
        assert report["fullquad"] and report["quality_flag"]["raised"]
        assert report["repair"]["fixes"] and "duplicates" in report["repair"]["area"]
    _check_folder(folder)


@pytest.mark.skipif(not G1.exists(), reason="../shared/reference/G1.json is not there")
def test_every_key_of_the_g1_run_is_documented(tmp_path):
    _run(G1, tmp_path / "g1")
    _check_folder(tmp_path / "g1")


def test_the_walk_fails_on_a_key_the_page_does_not_list(fixture_runs):
    report = json.loads((fixture_runs["clean"] / "report.json").read_text())
    report["scores"]["quality"]["eta_mystery"] = 1.0
    report["backend_stats"]["worker"]["check"]["unexplained"] = 2
    report["repair"]["fixes"].append({"kind": "merged_point", "why": "?"})
    assert _undocumented(report, "report.json") == ["backend_stats.worker.check.unexplained",
                                                    "repair.fixes.[].why", "scores.quality.eta_mystery"]


def test_every_row_says_what_its_key_is_once():
    for section, rows in _documented().items():
        keys = [".".join(pattern) for pattern, _ in rows]
        assert len(keys) == len(set(keys)), [k for k in keys if keys.count(k) > 1]
        assert all(meaning for _, meaning in rows), section


def test_every_measure_is_on_the_page_with_its_formula_and_source():
    table = [line for line in DOC.read_text(encoding="utf-8").split("## The measures", 1)[1].split("\n## ", 1)[0]
             .splitlines() if line.startswith("|") and not line.startswith(("| name", "|---"))]
    by_key = {}
    for line in table:
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
        assert len(cells) == 4 and all(cells), line
        for key in re.findall(r"`([^`]+)`", cells[1]):
            by_key[key] = cells
    for m in PAPER + WORST:
        assert m.key in by_key, f"measure {m.key} is not in docs/report.md's table"
        name, _, formula, source = by_key[m.key]
        assert name.replace("\\|", "|") == m.label, (m.key, name)
        assert len(formula) > 20 and len(source) > 5


@pytest.fixture(scope="module")
def score_text(fixture_runs) -> str:
    folder = fixture_runs["clean"]
    done = subprocess.run([sys.executable, "-m", "shipcad", "score", str(folder / "mesh.msh"), "--manifest",
                           str(folder / "manifest.json")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_score_and_the_run_summary_use_the_measures_names(fixture_runs, score_text):
    from mesher.stage import summary_lines

    report = json.loads((fixture_runs["clean"] / "report.json").read_text())
    summary = "\n".join(summary_lines(report))
    score_names = [line.split("  ")[0].strip() for line in score_text.splitlines()]
    for m in PAPER + WORST:
        assert f"{m.label} " in summary, (m.label, summary)
        assert any(name == m.label or name.startswith(f"{m.label} (") for name in score_names), (m.label, score_text)
    q = report["scores"]["quality"]
    for m in PAPER + WORST:  # the same figure under the same name
        if m.key != "n_elements":
            assert f"{m.label} {m.format(q[m.key])}" in summary
