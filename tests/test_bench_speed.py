"""bench/speed.py: it runs a model through `shipcad run`, measures the whole process tree
and writes its JSON."""
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "bench" / "speed.py"


def load_speed():
    spec = importlib.util.spec_from_file_location("bench_speed", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_one_fixture_gives_times_memory_counts_and_json(tmp_path):
    out = tmp_path / "speed.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--only", "deck_panel", "--grids", "none",
                           "--json", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "deck_panel" in done.stdout and "peak MiB" in done.stdout
    document = json.loads(out.read_text())
    [row] = document["models"]
    assert row["model"] == "deck_panel" and row["exit_code"] == 0
    assert row["wall_s"] > 0 and row["cpu_s"] > 0
    assert row["plates"] == len(json.loads((ROOT / "fixtures" / "deck_panel.json").read_text())["plates"])
    assert row["faces"] > 0 and row["elements"] == row["quads"] + row["trias"] > 0
    # the mesher runs in its own process: the tree's peak counts it beside shipcad
    assert {"shipcad", "mesher.worker"} <= set(row["peak_by_process_mb"])
    assert row["peak_tree_mb"] >= max(row["peak_by_process_mb"].values())
    assert {"fuse", "total"} <= set(row["repair_timings_s"])
    assert {"mesh", "score", "export"} <= set(row["mesh_timings_s"])
    assert set(document["imports"]) == {"import shipcad.cli", "shipcad --help", "shipcad validate"}
    # each stage's cost in the process that ran it: the mesher worker checks and meshes without OCP
    costs = row["resources"]
    assert {"repair", "mesh.check", "mesh.mesh", "score", "export.mesh.msh"} <= set(costs)
    assert costs["mesh.check"]["process"] == "mesher.worker" and costs["mesh.check"]["validity"] == "writer"
    assert 0 < costs["mesh.mesh"]["peak_rss_mb"] <= row["peak_by_process_mb"]["mesher.worker"] + 20
    assert "stage costs" in done.stdout


def test_peak_memory_sums_the_process_tree(tmp_path):
    speed = load_speed()
    # a parent holding ~100 MB that starts a child holding ~150 MB, both alive together
    child = "b = bytearray(150 * 2**20); import time; time.sleep(0.5)"
    parent = (f"import subprocess, sys; a = bytearray(100 * 2**20); "
              f"subprocess.run([sys.executable, '-c', {child!r}], check=True)")
    run = speed.measure([sys.executable, "-c", parent], tmp_path / "log")
    assert run["exit_code"] == 0
    assert run["peak_tree_mb"] >= 250
    assert 150 <= max(run["peak_by_process_mb"].values()) < 250  # per process, not summed
    # wait4's max RSS is per process too, but Linux counts in it the RSS this (large) pytest
    # process had when it forked the child, so only its lower bound is sure
    assert run["max_process_rss_mb"] >= 150
    assert run["cpu_s"] > 0
    assert 0 < run["peak_tree_pss_mb"] <= run["peak_tree_mb"] + 1


def test_scaling_compares_larger_grids_with_the_smallest():
    speed = load_speed()
    rows = [
        {"model": "grid_30x30", "grid": 30, "jobs": None, "plates": 400, "elements": 8000, "wall_s": 90.0,
         "cpu_s": 100.0, "peak_tree_mb": 900.0, "repair_timings_s": {"fuse": 30.0}, "mesh_timings_s": {}},
        {"model": "grid_15x15", "grid": 15, "jobs": None, "plates": 100, "elements": 2000, "wall_s": 20.0,
         "cpu_s": 25.0, "peak_tree_mb": 300.0, "repair_timings_s": {"fuse": 5.0}, "mesh_timings_s": {}},
    ]
    [result] = speed.scaling(rows)
    assert (result["big"], result["small"]) == ("grid_30x30", "grid_15x15")
    assert (result["plates"], result["wall"], result["cpu"], result["peak_memory"]) == (4.0, 4.5, 4.0, 3.0)
    assert result["stages"] == {"repair.fuse": 6.0}
    assert any("repair.fuse x6.0" in line for line in speed.scaling_lines(result))


def test_scaling_by_cpu_takes_each_step_s_own_work_from_the_timeline():
    speed = load_speed()

    def span(step, cpu, process="shipcad.repair"):
        return {"step": step, "process": process, "start_s": 0.0, "end_s": 1.0, "wall_s": 1.0, "cpu_s": cpu}

    def row(model, grid, fuse_cpu, group_cpu):
        return {"model": model, "grid": grid, "jobs": 2, "plates": grid * grid, "elements": grid * grid,
                "wall_s": 1.0, "cpu_s": 1.0, "peak_tree_mb": 1.0,
                "timeline": [span("repair", 100.0), span("repair.fuse", fuse_cpu), span("mesh.mesh", 50.0, "w"),
                             span("mesh.2d.group 1", group_cpu, "g"), span("mesh.2d.group 2", group_cpu, "g"),
                             span("mesh.extract", 0.1, "w")]}

    [result] = speed.scaling([row("grid_30x30", 30, 12.0, 3.0), row("grid_15x15", 15, 2.0, 1.0)])
    # the steps holding others ("repair", "mesh.mesh") and those under half a second are left out;
    # the face groups' spans are one step
    assert result["stages_cpu"] == {"repair.fuse": 6.0, "mesh.2d.groups": 3.0}
    lines = speed.scaling_lines(result)
    assert any("by CPU" in line and line.index("repair.fuse x6.0") < line.index("mesh.2d.groups x3.0")
               for line in lines)


def test_medians_over_repeats_reach_nested_stage_times():
    speed = load_speed()
    runs = [{"wall_s": w, "exit_code": c, "repair_timings_s": {"fuse": f}}
            for w, f, c in ((3.0, 1.0, 0), (1.0, 9.0, 3), (2.0, 2.0, 0))]
    merged = speed.median_of(runs)
    assert merged["wall_s"] == 2.0 and merged["repair_timings_s"] == {"fuse": 2.0} and merged["runs"] == 3
    assert merged["exit_code"] == 3  # a quality flag in any run is kept


def test_bad_options_are_refused_in_one_line(tmp_path):
    for options, words in ((["--grids", "15,x"], "--grids"), (["--only", "no_such_model"], "no_such_model"),
                           (["--jobs", "0"], "--jobs")):
        done = subprocess.run([sys.executable, str(SCRIPT), *options, "--no-imports",
                               "--json", str(tmp_path / "x.json")], cwd=ROOT, capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 2, options
        assert words in done.stderr and len(done.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "x.json").exists()


def test_jobs_values_reach_shipcad_run():
    speed = load_speed()
    assert speed.run_accepts_jobs()  # shipcad run --help lists --jobs
    assert speed.parse_jobs("1,2") == [1, 2] and speed.parse_jobs(None) == [None]
    for bad in ("0", "two", ""):
        with pytest.raises(speed.BenchError, match="--jobs"):
            speed.parse_jobs(bad)

def test_our_modules_are_compiled_before_the_runs_even_where_python_writes_no_bytecode(tmp_path, monkeypatch):
    speed = load_speed()
    for name in speed.PACKAGES:
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("VALUE = 1\n")
    monkeypatch.setattr(speed, "ROOT", tmp_path)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)  # as PYTHONDONTWRITEBYTECODE sets it
    assert speed.compile_bytecode() == "compiled"
    for name in speed.PACKAGES:
        assert list((tmp_path / name / "__pycache__").glob("__init__.*.pyc")), name


def test_a_package_folder_it_cannot_write_to_leaves_the_modules_as_they_are(tmp_path, monkeypatch):
    speed = load_speed()
    import compileall

    def refused(*args, **kwargs):
        raise PermissionError("read-only")

    monkeypatch.setattr(compileall, "compile_dir", refused)
    assert speed.compile_bytecode() == "not compiled"
