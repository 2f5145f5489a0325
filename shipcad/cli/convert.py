"""`shipcad convert INPUT -o OUT.json|OUT.yaml`: any input in the native schema."""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from .common import add_common, print_json

COMMANDS = {
    "convert": "write an input (legacy or native) in the native schema",
}
"""Command name -> its one-line help (what `shipcad --help` lists without building the rest)."""


def add(sub) -> None:
    p = sub.add_parser("convert", help=COMMANDS["convert"])
    p.add_argument("input", help="a dictionary: our JSON/YAML schema or legacy pyREMAKEmsh JSON")
    p.add_argument("-o", "--output", required=True, help="OUT.json, OUT.yaml or OUT.yml (format from the suffix)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    add_common(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..outputs import write_text, writing
    from ..readers import DUMPERS, native, read

    out = Path(args.output)
    dump = DUMPERS.get(out.suffix.lower())
    if dump is None:
        raise InputError(f"cannot tell the format from the suffix '{out.suffix}'; use {', '.join(DUMPERS)}",
                         f"output {out}")
    fmt = out.suffix.lower().lstrip(".").replace("yml", "yaml")
    if out.is_dir():
        raise InputError("is a folder; give a file name", f"output {out}")
    if out.exists() and Path(args.input).exists() and out.resolve() == Path(args.input).resolve():
        raise InputError("is the input file itself; give another name", f"output {out}")
    if out.exists() and not args.force:
        raise InputError("already exists; use --force to replace it", f"output {out}")
    if not out.parent.is_dir():
        raise InputError(f"folder {out.parent} does not exist", f"output {out}")
    model = read(args.input)
    data = native.to_dict(model)
    with writing(out.name, out.parent):
        write_text(out, dump(data))
    if args.json:
        print_json({"input": str(args.input), "output": str(out), "format": fmt, "plates": len(model.plates)})
    else:
        print(f"wrote {out} ({fmt}, {len(model.plates)} plates)")
    return 0
