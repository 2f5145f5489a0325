"""What a user installs is a wheel, not this source tree.

The wheel is built from the tree, installed into a fresh virtual environment outside
it, and `shipcad` is run from another folder on a copy of a bundled example. The new
environment gets the third-party dependencies from the test's own environment (a
`.pth` line naming its site-packages, which does not run that environment's own
`.pth` hooks, so an editable install of this project stays invisible); the project
itself comes only from the wheel, and the test checks that it does.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("shipcad", "mesher", "metrics")


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    # from a copy: setuptools reuses an in-tree build/ folder, which can hide a missing package
    source = base / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", "out", ".hypothesis", "fuzz-failures"))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(source)],
                           capture_output=True, text=True, timeout=600, cwd=base)
    if build.returncode != 0:
        pytest.fail(f"pip wheel failed:\n{build.stderr[-3000:]}")
    (wheel,) = dist.glob("shipcad-*.whl")
    env_dir = base / "env"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.check_output([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                        text=True).strip())
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                              "--no-index", str(wheel)], capture_output=True, text=True, timeout=600, cwd=base)
    if install.returncode != 0:
        pytest.fail(f"pip install of the wheel failed:\n{install.stderr[-3000:]}")
    (site / "_borrowed_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return {"wheel": wheel, "python": py, "site": site}


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["PYTHONNOUSERSITE"] = "1"
    return env


def _run(program: Path, args, cwd: Path, timeout=600):
    return subprocess.run([str(program), *args], capture_output=True, text=True, cwd=cwd, env=_clean_env(),
                          timeout=timeout)


def test_wheel_holds_every_package_of_the_tree(wheel_env):
    names = zipfile.ZipFile(wheel_env["wheel"]).namelist()
    in_wheel = {n.rsplit("/", 1)[0].replace("/", ".") for n in names if n.endswith("/__init__.py")}
    in_tree = {str(p.parent.relative_to(ROOT)).replace(os.sep, ".")
               for top in (*PACKAGES, "fixtures") for p in (ROOT / top).rglob("__init__.py")
               if "__pycache__" not in p.parts}
    assert in_tree <= in_wheel, sorted(in_tree - in_wheel)
    assert "shipcad/schema/shipcad.schema.json" in names
    assert {"mesher/report/viewer.js", "mesher/report/report.css"} <= set(names)


def test_installed_wheel_imports_from_itself_not_the_tree(wheel_env, tmp_path):
    code = "import shipcad, mesher.backends, metrics, shipcad.readers, shipcad.repair; print(shipcad.__file__)"
    result = _run(wheel_env["python"], ["-c", code], cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    where = Path(result.stdout.strip()).resolve()
    assert where.is_relative_to(wheel_env["site"].resolve()), where
    assert not where.is_relative_to(ROOT), where


def test_installed_wheel_runs_the_main_job_from_another_folder(wheel_env, tmp_path):
    work = tmp_path / "elsewhere"
    work.mkdir()
    shutil.copy(ROOT / "fixtures" / "deck_panel.json", work / "deck.json")
    shipcad = wheel_env["python"].with_name("shipcad")  # the console script pip made
    helped = _run(shipcad, ["--help"], cwd=work)
    assert helped.returncode == 0, helped.stderr
    assert "batch" in helped.stdout
    result = _run(shipcad, ["run", "deck.json", "-o", "out", "-q"], cwd=work)
    assert result.returncode in (0, 3), result.stderr
    out = work / "out"
    for name in ("geometry.brep", "geometry.step", "manifest.json", "mesh.msh", "mesh.inp", "report.json",
                 "report.html"):
        assert (out / name).stat().st_size > 0, name
    assert "Traceback" not in result.stderr
