"""Side by side with the predecessor: time, memory and mesh quality of pyREMAKEmsh and of
`shipcad run` on the same inputs, in alternated runs (issue 10's goals are ratios to it).

    python bench/predecessor.py --predecessor DIR [--python PY]
                                [--only G1,G2,W1|grid_30x30|FILE.json,...]
                                [--rounds 5] [--timeout S] [--json bench/predecessor.json]

A generated grid (`fixtures.generators.grid_structure`, grid_NxN) is written as legacy
JSON first (`bench/legacy.py`), and both tools read that file.

DIR is a copy of the public pyREMAKEmsh (its `Execute-pyREMAKEmsh.py` beside
`pyREMAKEmsh.py`; it is GPLv3 and not part of this project: get it yourself), PY an
interpreter with what it imports (gmsh, pygmsh 7.1, numpy < 2 for pygmsh's meshio;
default: DIR/venv/bin/python, else this one). Each round runs, per model, the
predecessor (`PY Execute-pyREMAKEmsh.py MODEL.json` in a fresh folder, where it writes
its files) and `python -m shipcad run MODEL.json -o OUT --force -q`, the one first on
even rounds and the other on odd ones, so that a machine getting slower or faster
weighs on both alike. Per run: wall time, CPU of the process tree, the largest single
process's max RSS (what `/usr/bin/time -v` reports) and the peak sum of RSS over the
tree (`speed.measure`).

The table gives the medians, the ratio of our median to the predecessor's over the
rounds where both finished, and the spread of the ratio within each round's pair (its
lowest and highest): on a noisy machine the pairs say more than two medians taken apart. Then the quality of both
meshes, scored alike (`metrics.score_file` on the predecessor's
RecombinedFinalMesh*.msh; our report.json's scores): elements, eta_bar, xi, tau,
delta, the smallest angle, the largest quad aspect ratio and hanging nodes. A model the
predecessor cannot mesh (it builds every plate as a flat surface, so W1's warped plates
stop it) is listed with its last error line and no ratio. Writes --json
(bench/*.json is gitignored); exit code 1 if one of our runs failed, 2 on bad options.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from speed import (  # noqa: E402
    OK_EXIT_CODES,
    REFERENCE,
    REFERENCE_MODELS,
    BenchError,
    compile_bytecode,
    environment,
    last_line,
    measure,
    read_json,
    write_json,
)

ENTRY = "Execute-pyREMAKEmsh.py"
FIGURES = ("wall_s", "cpu_s", "max_process_rss_mb", "peak_tree_mb")
QUALITY = ("n_elements", "n_quads", "n_trias", "eta_bar", "xi", "tau", "delta", "min_angle_deg", "max_quad_aspect")


def predecessor_python(folder: Path, given: str | None) -> Path:
    if given:
        return Path(given)
    own = folder / "venv" / "bin" / "python"
    return own if own.exists() else Path(sys.executable)


def check_predecessor(folder: Path, python: Path) -> None:
    if not (folder / ENTRY).is_file() or not (folder / "pyREMAKEmsh.py").is_file():
        raise BenchError(f"--predecessor {folder}: holds no {ENTRY} beside pyREMAKEmsh.py")
    if not python.exists():
        raise BenchError(f"--python {python}: no such interpreter")


def first_in(round_no: int) -> str:
    """Which tool a round runs first: the predecessor on even rounds, ours on odd ones."""
    return "predecessor" if round_no % 2 == 0 else "shipcad"


GRID = re.compile(r"grid_(\d+)x(\d+)")


def model_path(name: str, work: Path) -> Path:
    """A reference geometry's name (G1), a generated grid's (grid_30x30: written as legacy
    JSON into `work`, `legacy.to_legacy`) or a dictionary's path, in the legacy JSON the
    predecessor reads; both tools read the same file."""
    name = name.strip()
    if (REFERENCE / f"{name}.json").is_file():
        return REFERENCE / f"{name}.json"
    grid = GRID.fullmatch(name)
    if grid:
        from fixtures.generators import grid_structure
        from legacy import to_legacy
        from shipcad.readers import from_data

        path = work / f"{name}.json"
        path.write_text(json.dumps(to_legacy(from_data(grid_structure(*map(int, grid.groups())), name))))
        return path
    if Path(name).is_file():
        return Path(name).resolve()
    raise BenchError(f"--only: {name} is neither a reference geometry in {REFERENCE}, a grid_NxN nor a file")


def run_predecessor(folder: Path, python: Path, model: Path, work: Path, timeout: float | None) -> dict:
    out = work / f"{model.stem}-predecessor"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    log = work / f"{model.stem}-predecessor.log"
    run = measure([str(python), str(folder / ENTRY), str(model)], log, timeout, cwd=out)
    meshes = sorted(out.glob("RecombinedFinalMesh*.msh"))
    if run["exit_code"] != 0 or not meshes:
        run["error"] = "timed out" if run["timed_out"] else (last_line(log)
                                                              or f"exit code {run['exit_code']}, no mesh written")
    else:
        run["mesh"] = str(meshes[-1])
    return run


def run_ours(model: Path, work: Path, timeout: float | None) -> dict:
    out = work / f"{model.stem}-ours"
    log = work / f"{model.stem}-ours.log"
    run = measure([sys.executable, "-m", "shipcad", "run", str(model), "-o", str(out), "--force", "-q"], log, timeout)
    if run["exit_code"] not in OK_EXIT_CODES:
        run["error"] = "timed out" if run["timed_out"] else last_line(log)
    else:
        run["report"] = str(out / "report.json")
    return run


def quality_figures(scores: dict) -> dict:
    """The table's figures of a score (`metrics.score_file`'s, or a report.json's "scores")."""
    figures = {k: (scores.get("quality") or {}).get(k) for k in QUALITY}
    figures["hanging_nodes"] = (scores.get("conformity") or {}).get("hanging_nodes")
    return figures


def quality_of_predecessor(mesh: str) -> dict:
    from metrics import score_file

    return quality_figures(score_file(mesh))


def quality_of_ours(report: str) -> dict:
    return quality_figures(read_json(Path(report)).get("scores") or {})


def summary(pairs: list[tuple[dict, dict]]) -> dict:
    """Each side's medians over its own finished runs; over the rounds where both
    finished, the ratio of the medians and the lowest and highest ratio of a round's pair."""
    both = [(p, o) for p, o in pairs if "error" not in p and "error" not in o]
    row: dict = {"rounds": len(pairs), "rounds_both_ran": len(both)}
    ours = [o for _, o in pairs if "error" not in o]
    theirs = [p for p, _ in pairs if "error" not in p]
    for figure in FIGURES:
        row[f"ours_{figure}"] = statistics.median(r[figure] for r in ours) if ours else None
        row[f"predecessor_{figure}"] = statistics.median(r[figure] for r in theirs) if theirs else None
        if both:
            ratios = [o[figure] / p[figure] for p, o in both if p[figure]]
            row[f"ratio_{figure}"] = statistics.median(o[figure] for _, o in both) / \
                statistics.median(p[figure] for p, _ in both)
            row[f"pair_ratio_{figure}"] = [min(ratios), max(ratios)] if ratios else None
    errors = [p["error"] for p, _ in pairs if "error" in p]
    if errors:
        row["predecessor_error"] = errors[-1]
    errors = [o["error"] for _, o in pairs if "error" in o]
    if errors:
        row["our_error"] = errors[-1]
    return row


def _number(value, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def time_lines(rows: dict) -> list[str]:
    lines = [f"{'model':<6} {'rounds':>6} | {'wall s: theirs':>14} {'ours':>6} {'ratio':>6} {'pairs':>11} | "
             f"{'CPU s: theirs':>13} {'ours':>6} {'ratio':>6} | {'proc MiB: theirs':>16} {'ours':>5} {'ratio':>6}"]
    lines.append("-" * len(lines[0]))
    for model, row in rows.items():
        if row.get("rounds_both_ran", 0) == 0:
            why = row.get("predecessor_error") or row.get("our_error") or "no run"
            lines.append(f"{model:<6} {row['rounds']:>6} | ours {_number(row.get('ours_wall_s'))} s; "
                         f"the predecessor did not finish: {why[:90]}")
            continue
        pairs = row["pair_ratio_wall_s"]
        lines.append(
            f"{model:<6} {row['rounds_both_ran']:>6} | {_number(row['predecessor_wall_s']):>14} "
            f"{_number(row['ours_wall_s']):>6} {_number(row['ratio_wall_s'], 3):>6} "
            f"{_number(pairs[0], 2) + '-' + _number(pairs[1], 2):>11} | {_number(row['predecessor_cpu_s']):>13} "
            f"{_number(row['ours_cpu_s']):>6} {_number(row['ratio_cpu_s'], 3):>6} | "
            f"{_number(row['predecessor_max_process_rss_mb'], 0):>16} {_number(row['ours_max_process_rss_mb'], 0):>5} "
            f"{_number(row['ratio_max_process_rss_mb'], 2):>6}")
    return lines


def quality_lines(quality: dict) -> list[str]:
    head = (f"{'model':<6} {'mesh':<12} {'|T|':>7} {'quads':>7} {'trias':>6} {'eta_bar':>7} {'xi':>6} {'tau':>6} "
            f"{'delta':>6} {'min angle':>9} {'max aspect':>10} {'hanging':>7}")
    lines = [head, "-" * len(head)]
    for model, sides in quality.items():
        for side, q in sides.items():
            if not q:
                continue
            lines.append(
                f"{model:<6} {side:<12} {q['n_elements'] or 0:>7} {q['n_quads'] or 0:>7} {q['n_trias'] or 0:>6} "
                f"{_number(q['eta_bar'], 1):>7} {_number(q['xi'], 1):>6} {_number(q['tau'], 1):>6} "
                f"{_number(q['delta'], 2):>6} {_number(q['min_angle_deg'], 1):>9} "
                f"{_number(q['max_quad_aspect'], 1):>10} {q['hanging_nodes'] if q['hanging_nodes'] is not None else '-':>7}")
    return lines


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--predecessor", required=True, help=f"a folder holding pyREMAKEmsh.py and {ENTRY}")
    parser.add_argument("--python", default=None, help="the interpreter to run it with (default: DIR/venv/bin/python)")
    parser.add_argument("--only", default=",".join(REFERENCE_MODELS),
                        help="comma-separated reference models (G1), generated grids (grid_30x30) or legacy JSON files")
    parser.add_argument("--rounds", type=int, default=5, help="alternated runs of each tool per model")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per run before it is killed")
    parser.add_argument("--json", default=str(ROOT / "bench" / "predecessor.json"), help="where to write the results")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    return args


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    folder = Path(args.predecessor).resolve()
    python = predecessor_python(folder, args.python)
    with tempfile.TemporaryDirectory(prefix="shipcad-predecessor-") as tmp:
        work = Path(tmp)
        try:
            check_predecessor(folder, python)
            inputs = {Path(name).stem: model_path(name, work) for name in args.only.split(",") if name.strip()}
        except BenchError as exc:
            print(f"bench/predecessor.py: {exc}", file=sys.stderr)
            return 2
        document = {"environment": environment(), "predecessor": str(folder), "predecessor_python": str(python)}
        document["environment"]["bytecode"] = compile_bytecode()
        pairs: dict[str, list] = {m: [] for m in inputs}
        quality: dict[str, dict] = {}
        for round_no in range(args.rounds):
            for model, path in inputs.items():
                if first_in(round_no) == "predecessor":
                    theirs = run_predecessor(folder, python, path, work, args.timeout)
                    ours = run_ours(path, work, args.timeout)
                else:
                    ours = run_ours(path, work, args.timeout)
                    theirs = run_predecessor(folder, python, path, work, args.timeout)
                pairs[model].append((theirs, ours))
                print(f"round {round_no + 1} {model}: predecessor {theirs['wall_s']:.2f} s"
                      f"{' (' + theirs['error'][:60] + ')' if 'error' in theirs else ''}, ours {ours['wall_s']:.2f} s"
                      f"{' (' + ours['error'][:60] + ')' if 'error' in ours else ''}", flush=True)
                if round_no == args.rounds - 1:  # the meshes of the last round, scored alike
                    quality[model] = {
                        "predecessor": quality_of_predecessor(theirs["mesh"]) if "mesh" in theirs else None,
                        "shipcad": quality_of_ours(ours["report"]) if "report" in ours else None,
                    }
    rows = {model: summary(runs) for model, runs in pairs.items()}
    document["models"] = rows
    document["quality"] = quality
    document["runs"] = {model: [{"first": first_in(round_no),
                                 "predecessor": {k: p.get(k) for k in (*FIGURES, "exit_code", "error")},
                                 "shipcad": {k: o.get(k) for k in (*FIGURES, "exit_code", "error")}}
                                for round_no, (p, o) in enumerate(runs)] for model, runs in pairs.items()}
    print()
    for line in time_lines(rows):
        print(line)
    print()
    for line in quality_lines(quality):
        print(line)
    write_json(Path(args.json), document)
    print(f"-> {args.json}")
    return 1 if any("our_error" in row for row in rows.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
