"""`shipcad score MESH`: the paper's measures, class rules, conformity and the elements
across every web of any mesh meshio reads."""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError
from .common import add_common, positive_int, print_warnings, progress_display


def add(sub) -> None:
    p = sub.add_parser("score", help="score any mesh meshio reads")
    p.add_argument("mesh", help="a mesh file meshio reads (msh, vtu, bdf, inp...)")
    p.add_argument("--groups", action="store_true", help="with --json: include the per-group breakdown")
    p.add_argument("--group-key", default=None,
                   help="cell data naming the source entity of each element, for the per-group breakdown "
                        "(default: gmsh:physical, else gmsh:geometrical)")
    p.add_argument("--manifest", default=None, metavar="MANIFEST.json",
                   help="the manifest the mesh was made from: its web strips name the webs (plate:<id> groups)")
    p.add_argument("--webs", default=None, metavar="ID,...",
                   help="groups that are webs, one web each: plate ids or group names, comma-separated")
    p.add_argument("--elements-across", type=positive_int, default=None, metavar="N",
                   help="the web rule, elements across a web's height (default: the manifest's, else 4)")
    add_common(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from metrics import MeshReadError, format_summary, score_file, to_jsonable

    from mesher.progress import Step, report

    webs = web_selection(args)
    with progress_display(args) as progress:
        # a bar on a terminal, no plain line: a bad mesh file stays the one line on stderr
        report(progress, Step("read and score", detail=Path(args.mesh).name, logged=False))
        try:
            result = score_file(args.mesh, group_key=args.group_key, webs=webs)
        except MeshReadError as exc:
            raise InputError(str(exc)) from None
    print_warnings(args, result.get("warnings") or [], "the --json output")
    if args.json:
        if not args.groups:
            result.pop("groups", None)
        print(json.dumps(to_jsonable(result), indent=1))
    else:
        print(format_summary(result))
    return 0


def web_selection(args):
    """The webs as the arguments name them: a manifest, a list, or (neither) group names."""
    from metrics import WebSelection

    if args.manifest and args.webs:
        raise InputError("give --manifest or --webs, not both", "score")
    if args.manifest:
        groups, rule = manifest_webs(Path(args.manifest))
        return WebSelection(groups=groups, rule=args.elements_across or rule,
                            source=f"manifest {args.manifest} ({len(set(groups.values()))} webs)")
    if args.webs:
        names = tuple(w.strip() for w in args.webs.split(",") if w.strip())
        if not names:
            raise InputError(f"--webs {args.webs!r} names no group")
        return WebSelection(names=names, rule=args.elements_across or 4, source="--webs")
    return WebSelection(rule=args.elements_across or 4)


def manifest_webs(path: Path) -> tuple[dict, int]:
    """({"plate:<id>": web id} of the manifest's web strips, elements_across_web)."""
    where = f"manifest {path}"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"cannot read it: {' '.join(str(exc).split())}", where) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("faces"), list):
        raise InputError("faces: missing or not a list", where)
    sizes = doc.get("sizes") if isinstance(doc.get("sizes"), dict) else {}
    rule = sizes.get("elements_across_web") or 4
    if not isinstance(rule, int) or isinstance(rule, bool) or rule < 1:
        raise InputError(f"sizes.elements_across_web: {rule!r} is not a positive integer", where)
    groups: dict[str, int] = {}
    for i, face in enumerate(doc["faces"]):
        if not isinstance(face, dict) or face.get("role") != "web_strip":
            continue
        name = f"face {face.get('index', i + 1)}"
        web = face.get("web")
        if not isinstance(web, dict) or not _is_int(web.get("web")):
            raise InputError(f"{name}: web.web: missing or not an integer", where)
        for source in face.get("sources") or []:
            if isinstance(source, dict) and source.get("kind") == "plate":
                if not _is_int(source.get("id")):
                    raise InputError(f"{name}: sources.id: {source.get('id')!r} is not an integer", where)
                groups[f"plate:{source['id']}"] = web["web"]
    return groups, rule


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)
