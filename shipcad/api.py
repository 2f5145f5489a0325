"""The Python API: the same functions the CLI calls, one per stage.

    model = load("deck.json")                 # dictionary -> validated model
    repaired = repair(model)                  # model -> clean BREP + manifest + report
    write_repair(repaired, "out/")            # geometry.brep, geometry.step, manifest.json, repair-report.json
"""
from __future__ import annotations

from pathlib import Path

from .model import Model
from .outputs import prepare_folder, write_brep, write_json, write_step, write_text
from .readers import read
from .repair import Repaired, repair
from .validate import validate

REPAIR_OUTPUTS = ("geometry.brep", "geometry.step", "manifest.json", "repair-report.json")


def load(path: str | Path, tolerance: float | None = None) -> tuple[Model, list[str]]:
    """Read and validate an input file; returns the model and the validation warnings."""
    model = read(path)
    if tolerance is not None:
        model = model.with_tolerance(tolerance)
    warnings = validate(model)
    return model, warnings


def write_repair(repaired: Repaired, folder: str | Path, force: bool = False, extra_warnings=()) -> Path:
    folder = Path(folder)
    prepare_folder(folder, REPAIR_OUTPUTS, force)
    write_brep(folder / "geometry.brep", repaired.shape)
    names = [
        f"{f.role}:" + "+".join(f"{s.kind}{s.id}" for s in f.sources) + (f":strip{f.web.strip}" if f.web else "")
        for f in repaired.manifest.faces
    ]
    write_step(folder / "geometry.step", repaired.shape, names)
    write_text(folder / "manifest.json", repaired.manifest.dumps())
    report = dict(repaired.report)
    report["warnings"] = list(extra_warnings) + report["warnings"]
    write_json(folder / "repair-report.json", report)
    return folder


def repair_file(path: str | Path, folder: str | Path, tolerance: float | None = None, force: bool = False,
                progress=None) -> Repaired:
    model, warnings = load(path, tolerance)
    repaired = repair(model, progress=progress)
    repaired.report["warnings"] = warnings + repaired.report["warnings"]
    write_repair(repaired, folder, force)
    return repaired
