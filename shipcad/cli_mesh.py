"""The `mesh`, `run` and `score` subcommands."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .errors import InputError

EXIT_QUALITY_FLAG = 3


def _progress(args):
    if getattr(args, "quiet", False):
        return None
    return lambda message: print(f"  {message}", file=sys.stderr, flush=True)


def _settings(args):
    from .meshing import MeshSettings

    return MeshSettings(backend=args.backend, size=args.size, tau_min=args.tau_min,
                        max_elements=args.max_elements).check()


def cmd_mesh(args) -> int:
    from .cli import print_json, print_warnings
    from .meshing import mesh_stage, summary_lines

    stage = mesh_stage(args.input, args.output, _settings(args), force=args.force, progress=_progress(args))
    if args.json:
        print_json(stage.report)
    else:
        for line in summary_lines(stage.report):
            print(line)
        print_warnings(args, stage.report["messages"], "report.json")
    return EXIT_QUALITY_FLAG if stage.flagged else 0


def cmd_run(args) -> int:
    from .api import run_file
    from .cli import print_json, print_warnings, repair_summary
    from .meshing import summary_lines

    out = Path(args.output)
    repaired, stage = run_file(args.input, out, args.tolerance, _settings(args), force=args.force,
                               progress=_progress(args))
    if args.json:
        print_json(stage.report)
    else:
        print(repair_summary(repaired.report, out))
        for line in summary_lines(stage.report):
            print(line)
        print_warnings(args, repaired.report["warnings"] + stage.report["messages"], "the reports")
    return EXIT_QUALITY_FLAG if stage.flagged else 0


def cmd_score(args) -> int:
    from metrics import MeshReadError, format_summary, score_file, to_jsonable

    try:
        result = score_file(args.mesh, group_key=args.group_key)
    except MeshReadError as exc:
        raise InputError(str(exc)) from None
    if args.json:
        result.pop("groups", None) if not args.groups else None
        print(json.dumps(to_jsonable(result), indent=1))
    else:
        print(format_summary(result))
    return 0


def add_mesh_commands(sub, common) -> None:
    from mesher.backends import BACKENDS, DEFAULT_BACKEND

    from .cli import add_max_elements, percentage, positive_mm
    from .meshing import DEFAULT_TAU_MIN

    def mesh_options(p):
        p.add_argument("--backend", choices=sorted(BACKENDS), default=DEFAULT_BACKEND)
        p.add_argument("--size", type=positive_mm, default=None, help="global target element size in mm")
        p.add_argument("--tau-min", type=percentage, default=DEFAULT_TAU_MIN,
                       help="below this share of quads (%%) the full-quad mesh is written too (exit 3)")
        add_max_elements(p)
        p.add_argument("--force", action="store_true", help="replace earlier results in the output folder")

    p = sub.add_parser("mesh", help="repaired folder -> shell mesh (msh, vtu, bdf, inp) and report")
    p.add_argument("input", help="a folder written by `shipcad repair`")
    p.add_argument("-o", "--output", required=True)
    mesh_options(p)
    common(p)
    p.set_defaults(func=cmd_mesh)

    p = sub.add_parser("run", help="repair + mesh: all outputs of both stages in one folder")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--tolerance", type=float, default=None, help="modelling tolerance in mm (default 2)")
    mesh_options(p)
    common(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("score", help="score any mesh meshio reads")
    p.add_argument("mesh")
    p.add_argument("--groups", action="store_true", help="with --json: include the per-group breakdown")
    p.add_argument("--group-key", default=None, help="cell data naming the source entity of each element")
    common(p)
    p.set_defaults(func=cmd_score)
