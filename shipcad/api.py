"""The Python API: the same functions the CLI calls, one per stage.

    model, warnings = load("deck.json")       # dictionary -> validated model
    repaired = repair(model)                  # model -> clean BREP + manifest + report
    write_repair(repaired, "out/")            # geometry.brep, geometry.step, manifest.json, repair-report.json
    repaired, stage = run_file("deck.json", "out/", settings=MeshSettings(size=100))   # both stages

Every function that writes a folder checks all its arguments before any work, holds
the folder's lock, builds its files aside and swaps them in whole (`OutputFolder`):
an error or an interruption leaves the earlier results as they were.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InputError
from .model import Model
from .outputs import OutputFolder, write_brep, write_json, write_step, write_text, writing
from .readers import read

if TYPE_CHECKING:
    from .meshing import MeshSettings
    from .repair import Repaired
from .validate import validate

REPAIR_OUTPUTS = ("geometry.brep", "geometry.step", "manifest.json", "repair-report.json")


def repair(model: Model, progress=None) -> "Repaired":
    """Model -> clean BREP + manifest + report (`shipcad.repair.repair`). The geometry
    kernel is imported here, on first use, so that a command refused before any work
    (bad input, an absurd size) answers at once without loading it."""
    from mesher.resources import measured

    costs: dict = {}
    with measured("repair.load", costs):
        from .repair import repair as repair_model
    with measured("repair", costs):
        repaired = repair_model(model, progress=progress)
    repaired.report["resources"] = {**{name: {**value, "process": "shipcad"} for name, value in costs.items()},
                                    **repaired.report.get("resources", {})}  # + the repair's own steps
    return repaired


def load(path: str | Path, tolerance: float | None = None, max_elements: int | None = None) -> tuple[Model, list[str]]:
    """Read and validate an input file; returns the model and the validation warnings.
    With `max_elements`, a mesh target size that would make more elements is refused."""
    model = read(path)
    if tolerance is not None:
        model = model.with_tolerance(tolerance)
    warnings = validate(model)
    if max_elements is not None and model.hints.target_size is not None:
        check_model_budget(model, model.hints.target_size, max_elements, "mesh.target_size")
    return model, warnings


def model_area(model: Model) -> float:
    """Plate area of the dictionary, mm2 (openings not taken off: the estimate errs high)."""
    from .geom import corners_array, polygon_area

    return float(sum(polygon_area(corners_array(model, p)) for p in model.plates.values()))


def check_model_budget(model: Model, size: float, max_elements: int | None, what: str) -> None:
    from mesher.budget import elements_for_area, over_budget

    estimate = elements_for_area(model_area(model), size)
    if over_budget(estimate, max_elements):
        raise InputError(f"{what} {size:g} mm would make about {estimate:,} elements, more than "
                         f"--max-elements {max_elements:,}; use a larger size (or raise --max-elements)",
                         model.name)


def write_repair(repaired: Repaired, folder: str | Path, force: bool = False, extra_warnings=()) -> Path:
    """The repair's four files into `folder` (results of an earlier mesh there are
    stale once the geometry changes: they are replaced too, so need `force`)."""
    from .meshing import mesh_outputs

    with OutputFolder(folder, REPAIR_OUTPUTS, force, replaces=mesh_outputs()) as out:
        write_repair_files(repaired, out.path, extra_warnings)
    return Path(folder)


def write_repair_files(repaired: Repaired, folder: Path, extra_warnings=(), progress=None) -> None:
    """The four files straight into `folder` (a staging folder the caller owns); the
    report, written last, holds what writing each of the others cost (`resources`);
    `progress` counts the files."""
    from mesher.progress import counted
    from mesher.resources import measured

    costs = repaired.report.setdefault("resources", {})
    tick = counted(progress, "write geometry", REPAIR_OUTPUTS, "files")
    tick(0)
    with writing("geometry.brep"), measured("write.geometry.brep", costs):
        write_brep(folder / "geometry.brep", repaired.shape)
        if repaired.report.get("valid"):  # the repair checked the shape (BRepCheck_Analyzer): the mesher need not
            repaired.manifest.valid_brep_sha256 = hashlib.sha256((folder / "geometry.brep").read_bytes()).hexdigest()
    tick(1)
    with writing("geometry.step"), measured("write.geometry.step", costs):
        repaired.manifest.step = write_step(folder / "geometry.step", repaired.shape, repaired.manifest,
                                            repaired.manifest.tolerance)
    tick(2)
    with writing("manifest.json"), measured("write.manifest.json", costs):
        write_text(folder / "manifest.json", repaired.manifest.dumps())
    tick(3)
    for name in ("write.geometry.brep", "write.geometry.step", "write.manifest.json"):
        costs[name]["process"] = "shipcad"
    report = dict(repaired.report)
    report["warnings"] = list(extra_warnings) + report["warnings"]
    with writing("repair-report.json"):
        write_json(folder / "repair-report.json", report)
    tick(4)


def repair_file(path: str | Path, folder: str | Path, tolerance: float | None = None, force: bool = False,
                progress=None) -> Repaired:
    """Input file -> repaired folder. The input is read and checked, and the folder
    locked and checked, before the repair starts."""
    from .meshing import mesh_outputs

    model, warnings = load(path, tolerance)
    with OutputFolder(folder, REPAIR_OUTPUTS, force, replaces=mesh_outputs()) as out:
        repaired = repair(model, progress=progress)
        repaired.report["warnings"] = warnings + repaired.report["warnings"]
        write_repair_files(repaired, out.path, progress=progress)
    return repaired


@dataclass(frozen=True)
class RunOptions:
    """What `run` is asked for beside the input and the folder: the same typed options
    for `shipcad run` and every model of a batch (which hands them to its workers as JSON)."""

    tolerance: float | None = None
    mesh: MeshSettings = field(default_factory=lambda: _mesh_settings())
    force: bool = False

    def check(self) -> "RunOptions":
        import math

        if self.tolerance is not None and not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise InputError(f"--tolerance {self.tolerance!r} must be a positive number of mm", "run")
        self.mesh.check()
        return self

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> "RunOptions":
        data = json.loads(text)
        return RunOptions(tolerance=data["tolerance"], mesh=_mesh_settings(**data["mesh"]), force=data["force"])


def _mesh_settings(**values) -> "MeshSettings":
    """`shipcad.meshing.MeshSettings` (the mesher's modules load with it, not with this one)."""
    from .meshing import MeshSettings

    return MeshSettings(**values)


def run_model(path: str | Path, folder: str | Path, options: RunOptions | None = None, progress=None,
              freeze_heap: bool = False):
    """`run_file` with `RunOptions`: what `shipcad run` and the batch worker call."""
    options = (options or RunOptions()).check()
    return run_file(path, folder, options.tolerance, options.mesh, options.force, progress, freeze_heap)


def run_file(path: str | Path, folder: str | Path, tolerance: float | None = None, settings=None,
             force: bool = False, progress=None, freeze_heap: bool = False):
    """Input file -> repaired and meshed folder; returns (Repaired, MeshStage).
    `settings` is a `shipcad.meshing.MeshSettings` (default: its defaults). `freeze_heap`:
    a process that ends after this call keeps the repaired model out of the garbage
    collector's scans while it meshes, scores and exports (`mesher.resources.freeze_long_lived`)."""
    from .meshing import mesh_outputs, mesh_stage

    settings = (settings or _mesh_settings()).check()
    model, warnings = load(path, tolerance, max_elements=settings.max_elements)
    if settings.size is not None:
        check_model_budget(model, settings.size, settings.max_elements, "--size")
    with OutputFolder(folder, REPAIR_OUTPUTS + mesh_outputs(), force) as out:
        if progress:
            progress(f"repairing {model.name}: {len(model.plates)} plates, {len(model.rods)} rods")
        from .repair_process import repair_and_write

        repaired = repair_and_write(model, out.path, warnings, progress)  # in a child that ends here
        if progress:
            progress("meshing")
        stage = mesh_stage(out.path, out.path, settings, progress=progress, repair_report=repaired.report,
                           check_folder=False, freeze_heap=freeze_heap)
    return repaired, stage
