"""`shipcad score MESH`: the paper's measures, class rules and conformity of any mesh meshio reads."""
from __future__ import annotations

import json

from ..errors import InputError
from .common import add_common


def add(sub) -> None:
    p = sub.add_parser("score", help="score any mesh meshio reads")
    p.add_argument("mesh")
    p.add_argument("--groups", action="store_true", help="with --json: include the per-group breakdown")
    p.add_argument("--group-key", default=None, help="cell data naming the source entity of each element")
    add_common(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from metrics import MeshReadError, format_summary, score_file, to_jsonable

    try:
        result = score_file(args.mesh, group_key=args.group_key)
    except MeshReadError as exc:
        raise InputError(str(exc)) from None
    if args.json:
        if not args.groups:
            result.pop("groups", None)
        print(json.dumps(to_jsonable(result), indent=1))
    else:
        print(format_summary(result))
    return 0
