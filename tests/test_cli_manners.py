"""CLI manners (issue 13 item 6): `--version`, help text for every argument of every
subcommand, and every option's default in its help."""
from __future__ import annotations

import argparse
import importlib.metadata
import subprocess
import sys
from pathlib import Path

import pytest

import shipcad
from shipcad.cli import SUBCOMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]

DEFAULT_IS_A_RULE = {("batch", "--jobs")}
"""Options whose default depends on the machine: their help gives the rule ("min(2, CPUs)")."""


def _shipcad(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "shipcad", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def _subcommands(parser: argparse.ArgumentParser) -> tuple[argparse._SubParsersAction, dict]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action, action.choices


def _flag(action: argparse.Action) -> bool:
    return action.nargs == 0  # store_true, help, version: on or off, no value


def test_version_is_the_package_version():
    done = _shipcad("--version")
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"shipcad {importlib.metadata.version('shipcad')}\n"
    assert importlib.metadata.version("shipcad") == shipcad.__version__


def test_every_subcommand_is_listed_with_a_help_line():
    action, subs = _subcommands(build_parser())
    names = {name for module in SUBCOMMANDS for name in getattr(module, "COMMANDS", {})} | {"score"}
    assert set(subs) == names
    listed = {a.dest: a.help for a in action._choices_actions}
    assert set(listed) == names and all(listed.values()), listed
    # `shipcad --help` lists them without building the rest: the same lines
    top = " ".join(_shipcad("--help").stdout.split())
    for name, text in listed.items():
        assert f"{name} {' '.join(text.split())}" in top, name


def test_every_argument_of_every_subcommand_has_help():
    parser = build_parser()
    _, subs = _subcommands(parser)
    missing = [f"shipcad {a.option_strings or a.dest}" for a in parser._actions
               if not isinstance(a, argparse._SubParsersAction) and not a.help]
    for name, sub in subs.items():
        missing += [f"shipcad {name} {'/'.join(a.option_strings) or a.dest}" for a in sub._actions
                    if not a.help or a.help == argparse.SUPPRESS]
    assert not missing, missing


def _renderings(value) -> set[str]:
    if isinstance(value, bool):
        return {str(value), str(value).lower()}
    if isinstance(value, (int, float)):
        return {str(value), f"{value:g}", f"{value:,}", f"{value:,g}"}
    return {str(value)}


def test_every_option_with_a_default_shows_it_in_the_help():
    _, subs = _subcommands(build_parser())
    checked = 0
    for name, sub in subs.items():
        printed = " ".join(sub.format_help().split())
        formatter = sub._get_formatter()
        for action in sub._actions:
            if not action.option_strings or _flag(action) or action.default in (None, argparse.SUPPRESS):
                continue
            text = " ".join(formatter._expand_help(action).split())
            where = f"shipcad {name} {action.option_strings[-1]}"
            assert text in printed, where
            assert "default" in text, (where, text)
            if (name, action.option_strings[-1]) not in DEFAULT_IS_A_RULE:
                assert any(r in text for r in _renderings(action.default)), (where, action.default, text)
            checked += 1
    assert checked >= 15  # --backend, --tau-min, --max-elements, --memory-limit of mesh, run and batch, ...


def test_the_help_shows_the_defaults_as_a_user_reads_them():
    from mesher.budget import DEFAULT_MAX_ELEMENTS
    from mesher.stage import DEFAULT_TAU_MIN

    done = _shipcad("run", "--help")
    assert done.returncode == 0, done.stderr
    text = " ".join(done.stdout.split())
    assert f"(default {DEFAULT_TAU_MIN:g})" in text
    assert f"(default {DEFAULT_MAX_ELEMENTS:,})" in text
    assert "(default gmsh-pp)" in text
    assert "(default False)" not in text and "(default None)" not in text


@pytest.mark.parametrize("args", [["--version"], ["--help"]])
def test_version_and_help_load_no_stage(args):
    probe = ("import sys\nfrom shipcad.cli import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
             "print(' '.join(m for m in ('numpy', 'rich', 'gmsh', 'OCP', 'mesher.stage', 'shipcad.repair')"
             " if m in sys.modules), file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", probe, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.stderr.strip() == "", done.stderr


def test_a_bad_option_value_is_still_one_line_naming_the_option():
    done = _shipcad("run", "fixtures/deck_panel.json", "-o", "unused", "--tau-min", "120")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "--tau-min 120" in done.stderr


def test_a_command_collects_cyclic_garbage_rarely_and_a_library_caller_keeps_its_own():
    """The command's process raises the collector's thresholds (its full scans of the
    repaired model cost G1 a tenth of its CPU); importing the API leaves them alone."""
    code = ("import gc, sys\n"
            "import shipcad.api\n"
            "print('library', gc.get_threshold())\n"
            "from shipcad.cli import main\n"
            "code = main(['validate', sys.argv[1], '-q'])\n"
            "print('command', gc.get_threshold(), code)\n")
    result = subprocess.run([sys.executable, "-c", code, str(ROOT / "fixtures" / "deck_panel.json")], cwd=ROOT,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    from mesher.resources import COMMAND_GC_THRESHOLDS

    assert "library (700, 10, 10)" in result.stdout
    assert f"command {COMMAND_GC_THRESHOLDS} 0" in result.stdout
