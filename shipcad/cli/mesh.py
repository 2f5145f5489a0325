"""`shipcad mesh DIR -o DIR` (a repaired folder -> mesh.*, report.json) and
`shipcad run INPUT -o DIR` (repair + mesh into one folder)."""
from __future__ import annotations

from pathlib import Path

from ..exits import QUALITY_FLAG
from .common import (
    add_common,
    add_mesh_options,
    add_tolerance,
    mesh_settings,
    print_json,
    print_warnings,
    progress_display,
    repair_summary,
)


COMMANDS = {
    "mesh": "repaired folder -> shell mesh (msh, vtu, bdf, inp) and report",
    "run": "repair + mesh: all outputs of both stages in one folder",
}
"""Command name -> its one-line help (what `shipcad --help` lists without building the rest)."""


def add(sub) -> None:
    p = sub.add_parser("mesh", help=COMMANDS["mesh"])
    p.add_argument("input", help="a folder written by `shipcad repair`")
    p.add_argument("-o", "--output", required=True, help="output folder (it may be the input folder)")
    add_mesh_options(p)
    add_common(p)
    p.set_defaults(func=run_mesh)

    p = sub.add_parser("run", help=COMMANDS["run"])
    p.add_argument("input", help="a dictionary: our JSON/YAML schema or legacy pyREMAKEmsh JSON")
    p.add_argument("-o", "--output", required=True, help="output folder: the repair's and the mesh's files")
    add_tolerance(p)
    add_mesh_options(p)
    add_common(p)
    p.set_defaults(func=run_run)


def run_mesh(args) -> int:
    from ..meshing import mesh_stage, summary_lines

    settings = mesh_settings(args)
    with progress_display(args) as progress:
        stage = mesh_stage(args.input, args.output, settings, force=args.force, progress=progress, freeze_heap=True,
                           timeline=command_timeline(args))
    if args.json:
        print_json(stage.report)
    else:
        for line in summary_lines(stage.report):
            print(line)
        print_warnings(args, stage.report["messages"], "report.json")
    return QUALITY_FLAG if stage.flagged else 0


def run_run(args) -> int:
    from ..repair_process import drop_prefork, prefork

    prefork()  # the repair's child loads the kernel while this process loads the rest and reads the model
    try:
        return _run(args)
    finally:
        drop_prefork()


def _run(args) -> int:
    from ..api import RunOptions, run_model
    from ..meshing import summary_lines

    out = Path(args.output)
    options = RunOptions(tolerance=args.tolerance, mesh=mesh_settings(args), force=args.force)
    with progress_display(args) as progress:
        repaired, stage = run_model(args.input, out, options, progress=progress, freeze_heap=True,
                                    timeline=command_timeline(args))
    if args.json:
        print_json(stage.report)
    else:
        print(repair_summary(repaired.report, out))
        for line in summary_lines(stage.report):
            print(line)
        print_warnings(args, repaired.report["warnings"] + stage.report["messages"], "the reports")
    return QUALITY_FLAG if stage.flagged else 0


def command_timeline(args):
    """The command's timeline (report.json's `timeline`): from this process's start, with
    its start-up (the interpreter, the imports, reading the command line) as the first span."""
    from mesher.timeline import Timeline, clock, process_cpu, process_started

    began = process_started()
    if began is None:
        return Timeline()
    timeline = Timeline(origin=began)
    timeline.add("startup", began, clock(), process_cpu())
    return timeline
