"""One gmsh meshing run (`run`), shared by the gmsh backends.

1. `session.import_brep`: the BREP into gmsh, healing off (in the meshing process, the
   geometry check has had gmsh read it beside its text walk: the engine takes that model).
2. `match.match_entities`, `match.read_topology`: gmsh's entities in manifest terms.
3. `mesher.plan.make_plan`: sizes, embedded entities, divisions, structured faces.
4. `apply.apply_plan`: the plan set on the gmsh model.
5. `generate.generate_1d`: the curves' mesh (meanwhile, in a thread, the BREP parsed for
   the face groups' own models, `group_model.group_models`: Python while gmsh is in C);
   then `groups.mesh_in_groups`: the faces
   in groups, each in a forked child (`generate.generate_group_2d`), at most
   `MeshOptions.jobs` at a time (where the options allow it, `generate.groups_allowed`;
   otherwise `generate.generate`: everything in this process). Each child makes a model
   of its faces alone (`group_model`), with the plan's settings set on it again
   (`group_settings`), and, once its faces are meshed, moves the inner nodes of the
   plan's `relocated` faces towards square corners (`relocate.relocate_in_model`).
6. `extract.extract_groups` (or `extract.extract`): the mesh -> `ShellMesh` through
   `mesher.build`.
"""
from __future__ import annotations

import time

import numpy as np

from ...beside import Beside
from ...manifest import Manifest
from ...plan import make_plan
from ...resources import BusyBeside
from ...plan.parity import even_boundaries, odd_faces
from ..base import MeshingError, MeshOptions, MeshResult, engine_settings
from .apply import apply_plan
from ...build import RawMesh, build_mesh
from ...timeline import clock, process_cpu
from .extract import extract, extract_groups, normals_at, read_curves_and_points, read_mesh, sicn_stats
from .relocate import relocate_in_model
from .direct import faces_meshed_here, mesh_here, meshed_here_allowed
from .generate import curve_counts, generate, generate_1d, generate_group_2d, groups_allowed, remesh_curves
from .groups import GroupMesh, can_fork, curve_nodes, default_jobs, face_groups, group_costs, in_child, mesh_in_groups
from .curve_table import read as read_curve_table
from .group_model import curve_ends_of, drop_whole_model, group_models, group_settings
from .match import match_entities, read_topology
from .session import Session, import_brep, one_line, taken_curves, taken_queries, whole_file
from .settings import GmshSettings

PROCESS = "mesher.worker"
"""The process the engine's spans are put down to in the run's timeline (`mesher.timeline`)."""
GROUP_PROCESS = "mesher.group"


def settings_of(options: MeshOptions, preset: GmshSettings) -> GmshSettings:
    """The run's settings (`engines.base.engine_settings`)."""
    return engine_settings(options, preset, "gmsh")


def run(brep_path, manifest: Manifest, options: MeshOptions | None, preset: GmshSettings,
        backend: str) -> MeshResult:
    options = options or MeshOptions()
    settings = settings_of(options, preset)
    progress = options.progress
    messages: list[str] = []
    stats: dict = {"backend": backend}
    spans: list = []
    mark = Marks(spans)
    t_all = time.perf_counter()
    with Session(options.threads) as session:
        if progress:
            progress("import", 0.0)
        t0 = time.perf_counter()
        opts, notes = settings.gmsh_options(len(manifest.faces), in_groups=True)
        in_groups = bool(settings.grouped) and groups_allowed(opts) and can_fork()
        read_face_edges = import_brep(brep_path)
        queries = taken_queries()  # asked while the BREP was read ahead of the manifest, or None
        curves = taken_curves()  # where the check's reading holds the curves alone (curves_model)
        ents = match_entities(manifest, read_face_edges, queries, curves) if curves is not None and in_groups else None
        if curves is not None and (ents is None or not ents.faces_from_text):  # gmsh's faces needed: the whole file
            whole_file(brep_path)
            queries, curves, ents = None, None, None
        if ents is None:
            ents = match_entities(manifest, read_face_edges, queries)
        topology = read_topology(ents, manifest, queries)
        del queries
        messages += ents.notes
        stats["whole_model"] = "curves" if curves is not None else "faces"
        stats["time_import"] = time.perf_counter() - t0
        mark("mesh.import")
        stats["vertices_matched_by_position"] = ents.vertices_matched_by_position
        if progress:
            progress("constraints", 0.1)
        t0 = time.perf_counter()
        plan = make_plan(manifest, topology, settings.plan, options.size)
        topology.drop_tangents()
        apply_plan(plan, ents, settings)
        relocated = {ents.face_tag[f] for f in plan.relocated}
        stats.update(plan.stats)
        messages += plan.notes
        stats["time_constraints"] = time.perf_counter() - t0
        keep_out_of_collections()
        mark("mesh.constraints")
        if not in_groups:
            opts, notes = settings.gmsh_options(len(manifest.faces))
        messages += notes
        stats["gmsh_options"] = settings.reported(opts)
        if progress:
            progress("mesh 1D", 0.2)
        if in_groups:
            structured = {f for f, kind in plan.algorithm.items() if kind == "structured"}
            here = faces_meshed_here(plan, ents, curves) if meshed_here_allowed(settings, opts) else {}
            model_notes: list[str] = []

            def groups_ahead():  # Python alone, while gmsh meshes the curves: the BREP parsed for the groups' models
                models = group_models(brep_path, manifest, ents,
                                      lambda: group_settings(plan, ents, settings, opts, bumped), model_notes,
                                      source=curves)
                if models is None and curves is not None:  # the groups would cut faces the model does not hold
                    raise MeshingError("the whole model holds the curves alone, "
                                       "but the face groups have no models of their own")
                in_faces = face_groups(manifest, own_models=models is not None, structured=structured - set(here),
                                       apart=set(here))
                costs = group_costs(manifest, in_faces, plan.algorithm, plan.face_sizes, plan.size)
                return models, in_faces, costs, curve_ends_of(ents, topology)

            ahead = Beside(groups_ahead, "mesh.curve_table", spans, PROCESS)
            mark.beside(ahead)
            stats.update(generate_1d(opts, settings, plan.size))
            bumped: dict[int, int] = {}
            if settings.even_boundaries:
                t0 = time.perf_counter()
                counts = curve_counts(ents)
                unstructured = [f for f, kind in plan.algorithm.items() if kind != "structured"]
                bumped = even_boundaries(topology, counts, unstructured, set(plan.divisions),
                                         {e.index: e.length for e in manifest.edges})
                if bumped:
                    remesh_curves(bumped, ents, settings, opts)
                stats["faces_odd_boundary"] = len(odd_faces(topology, counts, unstructured))
                stats["edges_given_a_segment_for_even_faces"] = len(bumped)
                stats["time_1d"] += time.perf_counter() - t0
            mark("mesh.1d")
            t0 = time.perf_counter()
            jobs = options.jobs or default_jobs()
            models, in_faces, costs, ends = ahead.take()
            messages += model_notes
            curve_mesh = read_curve_table(ends)
            nodes = curve_nodes(curve_mesh)
            curves_and_points = RawMesh(node_ids=np.zeros(0, dtype=np.int64), coords=np.zeros((0, 3)))
            read_curves_and_points(manifest, ents, curves_and_points)
            if models is not None:  # the children make their own models: this one is not needed any more
                drop_whole_model(models, curve_mesh, topology, (plan.embedded_edges, plan.embedded_vertices), ends)
            del curve_mesh
            stats["time_curve_table"] = time.perf_counter() - t0
            keep_out_of_collections()
            mark("mesh.curve_table")
            meshed_here: list[GroupMesh] = []

            def mesh_faces_here():  # the structured faces on planes, from the curves' nodes alone, beside the groups
                began, cpu = clock(), process_cpu()
                meshed_here.append(mesh_here(here, plan, topology, ents, nodes))
                spans.append(("mesh.transfinite_here", PROCESS, began, clock(), process_cpu() - cpu))
                stats["faces_transfinite_here"] = len(here)
                stats["time_transfinite_here"] = clock() - began

            t0 = time.perf_counter()  # mesh_in_groups reports the 2D step, counting the faces
            unstructured = {ents.face_tag[f.index] for f in manifest.faces if f.index not in structured}
            grouped = mesh_in_groups(manifest, ents, in_faces, jobs,
                                     lambda tags, fallback: generate_group_2d(
                                         opts, settings, fallback, any(t in unstructured for t in tags)),
                                     plan.size, progress, costs, models, nodes,
                                     finish=lambda tags: relocate_in_model([t for t in tags if t in relocated]),
                                     curve_ends=ends, beside=options.busy_beside or BusyBeside(None),
                                     meanwhile=mesh_faces_here if here else None, faces_meanwhile=len(here))
            messages += grouped.notes
            stats.update(grouped.stats)
            stats["time_2d"] = time.perf_counter() - t0
            mark("mesh.2d")
            # what the groups' children were made from (the BREP parsed, the curve table):
            # 130 MB of the 30 x 30 grid, not needed to put the mesh together
            del models, in_faces, costs, ends
            curves = None
            spans.extend((f"mesh.2d.group {g + 1}", GROUP_PROCESS, m.started, m.ended, m.cpu)
                         for g, m in enumerate(grouped.meshes))
            if progress:
                progress("extract", 0.9)
            t0 = time.perf_counter()
            meshes = grouped.meshes + meshed_here
            mesh, quality, group_errors = extract_groups(manifest, meshes, nodes, curves_and_points)
            messages.extend(group_errors[:5])
        elif can_fork():  # all faces at once, but in a child all the same (see groups.in_child)
            def whole_model():
                session.gmsh.logger.stop()
                session.gmsh.logger.start()
                notes, times = generate(opts, settings, plan.size)
                times["faces_relocated"] = relocate_in_model(sorted(relocated))
                raw, sicn = read_mesh(manifest, ents)
                return notes, times, raw, sicn, session.log()

            notes, times, raw, sicn, log = in_child(whole_model, "the model")
            messages += notes
            stats.update(times)
            mark("mesh.1d_2d")
            if progress:
                progress("extract", 0.9)
            t0 = time.perf_counter()
            mesh = build_mesh(manifest, raw, lambda face, points: normals_at(ents.face_tag[face], points))
            quality = sicn_stats(sicn)
            messages.extend(one_line(m) for m in log if m.startswith("Error"))
        else:
            notes, times = generate(opts, settings, plan.size, progress)
            times["faces_relocated"] = relocate_in_model(sorted(relocated))
            messages += notes
            stats.update(times)
            mark("mesh.1d_2d")
            if progress:
                progress("extract", 0.9)
            t0 = time.perf_counter()
            mesh, quality = extract(manifest, ents)
        stats.update(quality)
        stats.update(n_nodes=len(mesh.nodes), n_quads=len(mesh.quads), n_trias=len(mesh.trias),
                     n_beams=len(mesh.beams))
        stats["time_extract"] = time.perf_counter() - t0
        mark("mesh.extract")
        errors = [m for m in session.log() if m.startswith("Error")]
        messages.extend(one_line(m) for m in errors[:5])
    stats["time_total"] = time.perf_counter() - t_all
    stats["timeline"] = spans
    if progress:
        progress("done", 1.0)
    return MeshResult(mesh=mesh, stats=stats, messages=messages, backend=backend)


def keep_out_of_collections() -> None:
    """The objects alive now (the entity maps, the topology, the plan, the curve nodes:
    millions on a large model) kept out of the garbage collector's full scans, which
    rescan every object each time a quarter more has piled up (15 x 15 grid: 12 full
    scans, 1.4 s of the meshing process's CPU) and, in a face group's child, write
    to every page they sit on. Never collected as cycles; freed by reference counting
    as before (nothing here holds cycles that matter). Only in the meshing process
    (`mesher.worker`), which ends after its job: not in a library caller's own."""
    import gc

    from ... import worker

    if worker.ends_after_job:
        gc.freeze()


class Marks:
    """Consecutive spans of this process's main thread: `mark(step)` ends the span of
    `step`, begun where the last one ended (or at the start). The CPU of the work run
    beside it (`beside`: a `mesher.beside.Beside`, which records its own span) is left out."""

    def __init__(self, spans: list):
        self.spans = spans
        self.others: list[Beside] = []
        self.last = self._now()

    def beside(self, other: Beside) -> None:
        self.others.append(other)

    def _now(self) -> tuple[float, float]:
        return clock(), process_cpu() - sum(other.cpu() for other in self.others)

    def __call__(self, step: str) -> None:
        now = self._now()
        self.spans.append((step, PROCESS, self.last[0], now[0], now[1] - self.last[1]))
        self.last = now
