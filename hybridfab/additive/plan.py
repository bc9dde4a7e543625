"""The print plan end to end: layout -> slicing -> sequencing -> transitions -> G-code -> verify.

:func:`run_plan` runs a job file's pipeline and writes ``DIR/plate.gcode``, ``DIR/plan.json``
and ``DIR/report.html``; :func:`run_resequence` starts from an external slicer's multi-part
G-code instead (same toolpaths, re-ordered with safe moves). Both go through :func:`plan_plate`,
which times every part's layers once, builds a :class:`~hybridfab.additive.sequence.Schedule` per
feasible strategy (and band height), picks the requested one or -- for ``auto`` -- the least
total time, writes it and verifies it with the independent verifier.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridfab.additive.layer_timing import shifted, time_parts
from hybridfab.additive.sequence import (
    STAGE_MAX_BANDS,
    Schedule,
    build_schedule,
    layer_lower_bound,
    strategy_options,
)
from hybridfab.additive.transitions import Clearance, MoveSettings, MoveTimer
from hybridfab.config.plan import PlanSettings
from hybridfab.errors import UserError, missing_file
from hybridfab.machine import Machine
from hybridfab.output import output_dir
from hybridfab.toolpath import Island, Layer, PartToolpath, Plate


class StrategyImpossible(UserError):
    """The requested strategy (or every allowed one) cannot print this plate; says why."""


class NotBuilt(str):
    """A candidate ``auto`` did not build: a proven lower bound on its total time
    (:func:`~hybridfab.additive.sequence.layer_lower_bound`) exceeds the best total found. The
    text says so; ``lower_bound_s`` and ``transitions_lower_bound`` are the bounds."""

    lower_bound_s: float
    transitions_lower_bound: int

    def __new__(cls, lower_bound_s: float, best_s: float, transitions_lower_bound: int):
        out = super().__new__(cls, f"not built: lower bound {lower_bound_s / 60:.2f} min > best {best_s / 60:.2f} min")
        out.lower_bound_s = float(lower_bound_s)
        out.transitions_lower_bound = int(transitions_lower_bound)
        return out

    def __reduce__(self):
        return (_not_built, (str(self), self.lower_bound_s, self.transitions_lower_bound))


def _not_built(text: str, lower_bound_s: float, transitions_lower_bound: int) -> NotBuilt:
    out = str.__new__(NotBuilt, text)
    out.lower_bound_s, out.transitions_lower_bound = lower_bound_s, transitions_lower_bound
    return out


def _candidate_row(v) -> dict:
    """plan.json's entry for a candidate that is not a schedule."""
    if isinstance(v, NotBuilt):
        return {"not_built": str(v), "lower_bound_s": v.lower_bound_s,
                "transitions_lower_bound": v.transitions_lower_bound}
    return {"infeasible": v}


@dataclass
class PlanOutcome:
    schedule: Schedule
    candidates: dict               # label -> Schedule or reason (str)
    gcode: str
    verdict: object | None
    estimate: dict | None
    results: list = field(default_factory=list)
    result_parts: list = field(default_factory=list)
    stage_s: dict = field(default_factory=dict)
    reason: str = ""
    stage_cpu_s: dict = field(default_factory=dict)   # CPU time per stage, s (this process and its workers)
    driver: object = None          # the run's hybridfab.driver.Driver: its run log has every call


def cpu_time() -> float:
    """CPU seconds used so far by this process and its waited-for children (the slicing workers)."""
    import os

    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def order_islands(part: PartToolpath) -> PartToolpath:
    """Islands of every layer in TSP order (open path from where the previous layer ended).

    Ordered by the fast evaluator :func:`~formulations.tsp.fast.shortest_tour` (exact Held-Karp
    for the few islands of a layer, ILS beyond), run in the slicing workers: a per-layer
    evaluator of the slicer's, not a stage of the plan."""
    from formulations.tsp.fast import shortest_tour

    pos = None
    for lay in part.layers:
        isl = [i for i in lay.islands if i.paths]
        if len(isl) >= 2:
            starts = np.array([i.start[:2] for i in isl])
            ends = np.array([i.end[:2] for i in isl])
            src = np.vstack([pos[:2] if pos is not None else starts[0], ends])
            D = np.zeros((len(isl) + 1,) * 2)
            D[:, 1:] = np.linalg.norm(src[:, None] - starts[None], axis=2)
            np.fill_diagonal(D, 0.0)
            tour, _ = shortest_tour(D, closed=False, start=0)
            lay.islands = [isl[int(t) - 1] for t in tour if t != 0]
        if lay.islands and lay.islands[-1].paths:
            pos = lay.islands[-1].end
    return part


def move_settings(plan: PlanSettings, slicing=None, machine: Machine | None = None) -> MoveSettings:
    kw = {}
    if slicing is not None:
        kw = dict(travel_speed_mm_s=slicing.travel_speed_mm_s, retract_mm=slicing.retract_length_mm,
                  retract_speed_mm_s=slicing.retract_speed_mm_s,
                  retract_min_travel_mm=slicing.retract_min_travel_mm)
    elif machine is not None:
        kw = dict(travel_speed_mm_s=machine.motion.travel_speed_mm_s)
    return MoveSettings(z_hop_mm=plan.z_hop_mm, xy_margin_mm=plan.xy_margin_mm, **kw)


def _fmt_min(s: float) -> str:
    return f"{s / 60:.2f} min"


def header_lines(s: Schedule, machine: Machine, reason: str) -> list[str]:
    return [f"machine: {machine.name}", f"strategy: {s.label}", f"reason: {reason}",
            f"band heights (mm): {', '.join(f'{t:.2f}' for t in s.band_tops_mm) or '-'}",
            f"estimated print time: {_fmt_min(s.print_s)}", f"cooling slowdown: {_fmt_min(s.cooling_s)}",
            f"travel between layers of a part: {_fmt_min(s.travel_s)}",
            f"inter-part transitions: {s.transitions}, {_fmt_min(s.transition_s)}",
            f"estimated total time: {_fmt_min(s.total_s)}"]


def _transition_problem(W, machine: Machine, ms: MoveSettings, plan: PlanSettings, name: str = ""):
    from formulations.transition import TransitionProblem

    mo = machine.motion
    dev = min(plan.deviation_mm, plan.z_hop_mm / 2)
    return TransitionProblem(W, np.array(mo.max_feed_mm_s.as_tuple()), np.array(mo.max_accel_mm_s2.as_tuple()),
                             path_vmax_mm_s=ms.travel_speed_mm_s, path_amax_mm_s2=mo.accel_travel_mm_s2,
                             deviation_mm=dev, z_safe_mm=float(W[:, 2].max()), lift_radius_mm=2 * dev + 1e-3,
                             retract_mm=ms.retract_mm, retract_speed_mm_s=ms.retract_speed_mm_s, name=name)


def _timed_moves(schedule: Schedule, machine: Machine, ms: MoveSettings, plan: PlanSettings, driver):
    """The transition stage on every inter-part move of the chosen plan, through the driver.

    The default chain (``stop``) keeps the times the schedule already has: they come from the
    evaluator :func:`formulations.transition.stop_time_batch`, ``stop``'s exact answer for many
    moves at once; the longest move is solved once more by the stage as a recorded cross-check.
    Any other chain times and shapes every move: its time replaces the schedule's, and its
    profile is what the G-code writes ({item: [(xyz, feed), ...]}; a move the chain finds no
    solution for stays sharp, at the evaluator's time, and the run log counts it).
    """
    from formulations.transition.path import dedupe

    idx = [int(i) for i in np.flatnonzero(schedule.inter)]
    if driver.uses_default("transition", ("stop",)):
        driver.evaluated("transition", "stop_time_batch", label="every inter-part move",
                         summary={"moves": len(idx), "total_s": float(schedule.move_s[idx].sum()) if idx else 0.0})
        _stop_check(schedule, machine, ms, driver)
        return None
    out = {}
    longest, failed, solved = None, 0, 0
    t0 = time.perf_counter()
    for i in idx:
        W = dedupe(schedule.waypoints[i])
        if len(W) < 2:
            continue
        res = driver.solve("transition", _transition_problem(W, machine, ms, plan, f"move into item {i}"),
                           label=f"move into item {i}", record=False)
        if not res.status.has_solution:
            failed += 1
            continue
        solved += 1
        q = np.asarray(res.solution.q_mm)
        t = np.asarray(res.solution.t_s)
        moving = np.r_[True, np.linalg.norm(np.diff(q[:, :3], axis=0), axis=1) > 1e-6]
        q, t = q[moving], t[moving]
        out[i] = [(q[m, :3], float(np.linalg.norm(q[m, :3] - q[m - 1, :3]) / max(t[m] - t[m - 1], 1e-9)))
                  for m in range(1, len(q))]
        schedule.move_s[i] = res.objective
        if longest is None or res.objective > longest.objective:
            longest = res
    schedule.transition_s = float(schedule.move_s[schedule.inter].sum())
    summary = {"moves": len(idx), "solved": solved, "no_solution": failed, "total_s": schedule.transition_s,
               "wall_time_s": time.perf_counter() - t0}
    if longest is not None:
        driver.record("transition", longest, label="every inter-part move (longest shown)", summary=summary)
    else:
        driver.evaluated("transition", "stop_time_batch", label="every inter-part move",
                         summary={**summary, "note": "the chain solved no move; the evaluator's times stand"})
    return out


def part_heights(plate: Plate) -> list[float]:
    """Every part's height (:attr:`PartToolpath.height_mm`), once per distinct toolpath: a
    translated copy has its origin's height plus its vertical offsets (the same number: the
    highest layer moved, as every layer is)."""
    roots: dict = {}
    out = []
    for tp in plate.parts:
        root, shifts = tp.origin if tp.origin is not None else (tp, ())
        if id(root) not in roots:
            roots[id(root)] = (root, root.height_mm)
        h = roots[id(root)][1]
        if any(d[2] != 0.0 for d in shifts):
            h = tp.height_mm
        out.append(h)
    return out


def _layer_timings(plate: Plate, machine: Machine, ms: MoveSettings):
    """Layer timings of every part (once per distinct toolpath: copies share them) and layer heights."""
    timings = time_parts(plate.parts, machine, travel_speed_mm_s=ms.travel_speed_mm_s)
    z = [np.array([lay.z_mm for lay in p.layers]) for p in plate.parts]
    return timings, z


def _options(machine: Machine, bboxes, names, heights_mm, plan: PlanSettings, ms: MoveSettings, *,
             requested: str = "auto", compare: bool = False, band_height_mm: float | None = None,
             z_clearance_mm: float = 1.0, allowed: tuple[str, ...] | None = None, prefer_order=None):
    """The strategies to build on a placement: ({name: band heights to try, or why impossible},
    the names wanted, in order, and the one-by-one order (None when sequential is impossible));
    raises :class:`StrategyImpossible` as :func:`_candidates` says."""
    opts = strategy_options(bboxes, heights_mm, machine, names=names, z_clearance_mm=z_clearance_mm,
                            band_height_mm=band_height_mm, divisors=plan.band_divisors,
                            xy_margin_mm=ms.xy_margin_mm)
    seq_order = None
    if isinstance(opts.get("sequential"), list):
        from hybridfab.additive.strategy import sequential_order

        seq_order = [int(k) for k in sequential_order(heights_mm, machine, z_clearance_mm, names, bboxes,
                                                      margin_mm=ms.xy_margin_mm, prefer=prefer_order)[0]]
    if allowed is not None:
        opts = {k: v for k, v in opts.items() if k in allowed or k == requested}
    wanted = list(opts) if (requested == "auto" or compare) else [requested]
    if requested != "auto" and isinstance(opts.get(requested), str):
        raise StrategyImpossible(f"strategy {requested!r} is impossible on this plate: {opts[requested]}")
    if requested == "auto" and all(isinstance(v, str) for v in opts.values()):
        raise StrategyImpossible("no strategy is possible on this plate: "
                                 + "; ".join(f"{k}: {v}" for k, v in opts.items()))
    return opts, wanted, seq_order


def _strategy_schedules(timings, z, clearance: Clearance, machine: Machine, heights_mm, plan: PlanSettings,
                        ms: MoveSettings, name: str, dz, seq_order, memo: dict) -> list:
    """The schedules of one strategy and band height on a placement, in the order the
    comparison lists them: the plain one, then (cooling on) the same with cooling groups when
    some group has several parts. ``memo``: the placement's :func:`build_schedule` memo (the
    plain bands and the bands with groups share their orders' programme)."""
    out = [build_schedule(timings, z, clearance, machine, ms, strategy=name, band_height_mm=dz,
                          cooling=plan.cooling, tsp_solver=None, heights_mm=heights_mm,
                          order=seq_order, memo=memo)]
    if name == "band" and plan.cooling and machine.cooling.min_layer_time_s > 0:
        # the same bands with cooling groups (small parts share their layers' cooling time)
        s = build_schedule(timings, z, clearance, machine, ms, strategy=name, band_height_mm=dz,
                           cooling=True, tsp_solver=None, heights_mm=heights_mm, groups=True, memo=memo)
        if any(len(g) > 1 for band in s.groups for g in band):    # else: the plain bands
            out.append(s)
    if name == "sequential" and plan.cooling and machine.cooling.min_layer_time_s > 0:
        # runs of consecutive parts of the order printed layer by layer (shared cooling)
        s = build_schedule(timings, z, clearance, machine, ms, strategy=name, cooling=True,
                           tsp_solver=None, heights_mm=heights_mm, order=seq_order, groups=True)
        if s.groups is not None and any(len(g) > 1 for band in s.groups for g in band):
            out.append(s)
    return out


def _candidates(timings, z, machine: Machine, footprints, names, heights_mm, plan: PlanSettings, ms: MoveSettings,
                *, requested: str = "auto", compare: bool = False, band_height_mm: float | None = None,
                z_clearance_mm: float = 1.0, allowed: tuple[str, ...] | None = None, prefer_order=None):
    """Every schedule to compare on this placement ({label: Schedule or why impossible}), the
    placement's Clearance, the one-by-one order (None when sequential is impossible) and the
    placement's memo of :func:`build_schedule` (for more schedules on it)."""
    memo: dict = {}
    clearance = Clearance(footprints, machine, ms.xy_margin_mm)
    bboxes = np.array([f.bounds for f in footprints])
    opts, wanted, seq_order = _options(machine, bboxes, names, heights_mm, plan, ms, requested=requested,
                                       compare=compare, band_height_mm=band_height_mm,
                                       z_clearance_mm=z_clearance_mm, allowed=allowed, prefer_order=prefer_order)
    candidates: dict = {}
    for name in wanted:
        o = opts[name]
        if isinstance(o, str):
            candidates[name] = o
            continue
        for dz in o:
            for s in _strategy_schedules(timings, z, clearance, machine, heights_mm, plan, ms, name, dz,
                                         seq_order, memo):
                candidates[s.label] = s
    return candidates, clearance, seq_order, memo


def plan_plate(plate: Plate, machine: Machine, footprints, names, heights_mm, plan: PlanSettings, ms: MoveSettings,
               *, requested: str = "auto", compare: bool = False, band_height_mm: float | None = None,
               z_clearance_mm: float = 1.0, advance=None, stage_s=None,
               allowed: tuple[str, ...] | None = None, states: dict | None = None, driver=None,
               scored: tuple | None = None, prefer_order=None, stage_cpu_s: dict | None = None) -> PlanOutcome:
    """Time, sequence, write and verify a plate; see the module doc.

    allowed : the strategies ``auto`` may choose from (default every one); the others are not
        evaluated. When none of them is feasible, :class:`StrategyImpossible` names why.
    states : an imported plate's temperatures and fan per block in its own order
        (:func:`hybridfab.gcode.plan_writer.slicer_states`), restored in the new order
    driver : the run's :class:`~hybridfab.driver.Driver` (default: one from ``plan``): the tsp
        and transition stages go through it, and its run log is the outcome's ``results``.
    scored : (timings, z, candidates, clearance, seq_order, memo) already computed for this plate with
        the same settings (:func:`score_layout`): not timed and sequenced again
    prefer_order : a one-by-one print order to keep when every pair allows it (the layout's)"""
    from hybridfab.driver import Driver

    driver = Driver.from_sections(plan=plan) if driver is None else driver
    n_calls = len(driver.log.calls)
    advance = advance or (lambda n=1, description=None: None)
    stage_s = {} if stage_s is None else stage_s
    stage_cpu_s = {} if stage_cpu_s is None else stage_cpu_s
    t0, c0 = time.perf_counter(), cpu_time()
    advance(0, "timing layers")
    if scored is None:
        timings, z = _layer_timings(plate, machine, ms)
    else:
        timings, z = scored[0], scored[1]
    stage_s["timing"] = time.perf_counter() - t0
    stage_cpu_s["timing"] = cpu_time() - c0
    advance(1)
    t0, c0 = time.perf_counter(), cpu_time()
    advance(0, "sequencing")
    if scored is None:
        candidates, clearance, seq_order, memo = _candidates(timings, z, machine, footprints, names, heights_mm,
                                                             plan, ms, requested=requested, compare=compare,
                                                             band_height_mm=band_height_mm,
                                                             z_clearance_mm=z_clearance_mm, allowed=allowed,
                                                             prefer_order=prefer_order)
    else:
        candidates, clearance, seq_order, memo = dict(scored[2]), scored[3], scored[4], scored[5]
    feasible = [s for s in candidates.values() if isinstance(s, Schedule)]
    # a requested strategy means exactly it; auto may also take bands with cooling groups
    pool = feasible if requested == "auto" else [s for s in feasible if s.strategy == requested and s.groups is None]
    chosen = min(pool, key=lambda s: s.total_s)
    comp = "; ".join(f"{k} {v.total_s / 60:.2f} min" if isinstance(v, Schedule)
                     else f"{k}: {v}" if isinstance(v, NotBuilt) else f"{k}: impossible"
                     for k, v in candidates.items())
    reason = (f"{'auto: least estimated total time' if requested == 'auto' else 'requested'} "
              f"({comp})")
    n_bands = len(set(chosen.band))
    if driver.enabled("tsp") and n_bands <= STAGE_MAX_BANDS:
        # the chosen order once more through the TSP stage (a Result per band of 2+ parts)
        again = build_schedule(timings, z, clearance, machine, ms, strategy=chosen.strategy,
                               band_height_mm=chosen.band_height_mm, cooling=plan.cooling,
                               heights_mm=heights_mm, groups=chosen.groups is not None, driver=driver,
                               order=seq_order, memo=memo)
        if again.total_s <= chosen.total_s + 1e-9:
            chosen = candidates[chosen.label] = again
    else:
        why = (f"{n_bands} bands: more than {STAGE_MAX_BANDS}" if driver.enabled("tsp")
               else "the tsp stage is off in this job (tsp_solver = \"\")")
        driver.evaluated("tsp", "shortest_tour", label="band orders",
                         summary={"bands": n_bands, "why": why})
    stage_s["sequencing"] = time.perf_counter() - t0
    stage_cpu_s["sequencing"] = cpu_time() - c0
    advance(1)
    t0, c0 = time.perf_counter(), cpu_time()
    advance(0, "transitions")
    shaped = _timed_moves(chosen, machine, ms, plan, driver)
    stage_s["transitions"] = time.perf_counter() - t0
    stage_cpu_s["transitions"] = cpu_time() - c0
    advance(1)
    t0, c0 = time.perf_counter(), cpu_time()
    advance(0, "writing G-code")
    from hybridfab.gcode.plan_writer import write_schedule

    text = write_schedule(plate, chosen, machine, MoveTimer(machine, ms), flavor=plan.flavor,
                          header=header_lines(chosen, machine, reason), label_objects=plan.label_objects,
                          shaped=shaped, states=states)
    stage_s["gcode"] = time.perf_counter() - t0
    stage_cpu_s["gcode"] = cpu_time() - c0
    advance(1)
    verdict, est = None, None
    if plan.verify or plan.estimate:
        from hybridfab.gcode.parser import parse_gcode

        t0, c0 = time.perf_counter(), cpu_time()
        parsed = parse_gcode(text)
        stage_s["parse"] = time.perf_counter() - t0
        stage_cpu_s["parse"] = cpu_time() - c0
        if plan.verify:
            t0, c0 = time.perf_counter(), cpu_time()
            advance(0, "verifying")
            verdict = verify_plan(parsed, machine, footprints, names)
            stage_s["verify"] = time.perf_counter() - t0
            stage_cpu_s["verify"] = cpu_time() - c0
            stage_cpu_s.update({f"verify.{k}": v for k, v in verdict.cpu_s.items()})
        if plan.estimate:
            from hybridfab.gcode.estimate import estimate_parsed

            t0, c0 = time.perf_counter(), cpu_time()
            e = estimate_parsed(parsed, machine, use_file_limits=False)
            est = {"total_s": e.total_s, "print_s": e.print_s, "travel_s": e.travel_s,
                   "transition_s": e.transition_s, "transitions": e.transitions,
                   "plan_total_s": chosen.total_s, "relative_difference": e.total_s / chosen.total_s - 1.0
                   if chosen.total_s > 0 else 0.0}
            stage_s["estimate"] = time.perf_counter() - t0
            stage_cpu_s["estimate"] = cpu_time() - c0
    advance(1)
    results = [a for c in driver.log.calls[n_calls:] for a in c.attempts]
    return PlanOutcome(chosen, candidates, text, verdict, est, results, [""] * len(results), stage_s, reason,
                       driver=driver, stage_cpu_s=stage_cpu_s)


def _stop_check(s: Schedule, machine: Machine, ms: MoveSettings, driver) -> None:
    """The longest inter-part move solved once by the transition stage (``stop``): its Result in
    the run log, with the schedule's (evaluator's) time for the same move as ``evaluator_s``
    (the schedule's move also counts the retract/prime as the writer emits them)."""
    from formulations.transition import TransitionProblem
    from formulations.transition.path import dedupe

    idx = np.flatnonzero(s.inter) if s.inter.any() else np.flatnonzero([w is not None for w in s.waypoints])
    if not len(idx):
        idx = np.array([0])
    i = int(idx[np.argmax(s.move_s[idx])])
    W = s.waypoints[i] if s.waypoints[i] is not None else np.array([[0, 0, 0], [1, 0, 0.0]])
    mo = machine.motion
    prob = TransitionProblem(dedupe(W) if len(dedupe(W)) >= 2 else np.array([[0, 0, 0], [1e-3, 0, 0.0]]),
                             np.array(mo.max_feed_mm_s.as_tuple()), np.array(mo.max_accel_mm_s2.as_tuple()),
                             path_vmax_mm_s=ms.travel_speed_mm_s, path_amax_mm_s2=mo.accel_travel_mm_s2,
                             retract_mm=ms.retract_mm, retract_speed_mm_s=ms.retract_speed_mm_s,
                             name=f"longest move (item {i})")
    driver.solve("transition", prob, label=f"longest move (item {i})", time_limit_s=1.0,
                 summary={"evaluator_s": float(s.move_s[i])})


def verify_plan(parsed, machine: Machine, footprints, names):
    from hybridfab.gcode.verify import PartFootprint, Verifier

    parts = [PartFootprint(n, np.asarray(f.exterior.coords)[:-1]) for n, f in zip(names, footprints)
             if not f.is_empty and f.geom_type == "Polygon"]
    return Verifier(machine).verify(parsed, parts)


# -- job files ---------------------------------------------------------------------------------
_PENDING: list = []   # what forked slicing workers read (inherited memory, not pickled)


def _slice_pending(i: int) -> PartToolpath:
    import multiprocessing

    mesh, slicing, machine, name = _PENDING[i]
    if slicing.engine == "prusaslicer":
        from hybridfab.additive.prusaslicer import slice_part

        return slice_part(mesh, slicing, machine, name)   # PrusaSlicer orders its own islands
    from hybridfab.additive.slicing import slice_mesh, slicer

    if multiprocessing.parent_process() is not None:
        slicer.PARALLEL_LAYERS = False      # a worker of a pool of parts: the other CPUs are busy
    return order_islands(slice_mesh(mesh, slicing, machine, name=name, cooling=False))


def _slice_all(jobs: list, workers: int) -> list[PartToolpath]:
    """Slice (mesh, slicing, machine, name) jobs, in forked processes when there are several."""
    import multiprocessing
    import os

    global _PENDING
    workers = min(len(jobs), workers or os.cpu_count() or 1)
    if workers < 2 or "fork" not in multiprocessing.get_all_start_methods():
        _PENDING = jobs
        try:
            return [_slice_pending(i) for i in range(len(jobs))]
        finally:
            _PENDING = []
    from concurrent.futures import ProcessPoolExecutor

    _PENDING = jobs
    try:
        # the biggest meshes first, so that the last one to finish is a small one
        order = sorted(range(len(jobs)), key=lambda i: -len(jobs[i][0].faces))
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork")) as ex:
            futures = {i: ex.submit(_slice_pending, i) for i in order}
            return [futures[i].result() for i in range(len(jobs))]
    finally:
        _PENDING = []


def part_settings(job) -> dict:
    """{[[parts]] index: SliceSettings} for the parts whose 3MF object has its own settings."""
    import dataclasses

    out = {}
    for i, spec in enumerate(job.parts):
        if spec.slicing:
            try:
                out[i] = dataclasses.replace(job.slicing, **dict(spec.slicing))
            except (TypeError, ValueError) as exc:
                raise UserError(f"part {spec.label!r}: its per-object settings {dict(spec.slicing)}: {exc}") from None
    return out


def slicing_record(job) -> dict:
    """plan.json's ``slicing``: the settings every part was sliced with (``settings``; ``parts``:
    the parts with their own, by name), so that the printed layers can be rebuilt later (carving
    measures its depth from them)."""
    import dataclasses

    per = part_settings(job)
    return {"settings": dataclasses.asdict(job.slicing),
            "parts": {job.parts[i].label: dataclasses.asdict(s) for i, s in per.items()}}


def slice_layout(layout, slicing, machine: Machine, advance=None, workers: int = 0,
                 per_spec: dict | None = None) -> Plate:
    """Slice every placed part (copies of one [[parts]] entry are sliced once and moved), with the
    built-in slicer or, for ``slicing.engine = "prusaslicer"``, with PrusaSlicer (supports included).

    workers : processes slicing different parts at once (0: one per CPU; 1: no subprocess)
    per_spec : {[[parts]] index: SliceSettings} for parts with their own settings
    """
    per_spec = per_spec or {}
    advance = advance or (lambda n=1, description=None: None)
    external = slicing.engine == "prusaslicer"
    if external:
        from hybridfab.additive import prusaslicer

        if not prusaslicer.available():
            raise UserError(prusaslicer.MISSING)
    meshes = layout.placed_meshes()
    first: dict[int, int] = {}
    for i, p in enumerate(layout.parts):
        first.setdefault(p.spec, i)
    jobs = [(meshes[i][1], per_spec.get(spec, slicing), machine, meshes[i][0]) for spec, i in first.items()]
    advance(0, f"slicing {len(jobs)} part{'s' if len(jobs) != 1 else ''}")
    sliced = dict(zip(first, _slice_all(jobs, workers)))
    parts = []
    for p, (name, _) in zip(layout.parts, meshes):
        base = sliced[p.spec]
        if first[p.spec] == len(parts):
            tp = base
        else:
            T0 = layout.parts[first[p.spec]].transform
            d = p.transform[:3, 3] - T0[:3, 3]
            tp = base.translated(float(d[0]), float(d[1]))
            tp.name = name
        parts.append(tp)
        advance(1)
    if external:
        # imported paths carry PrusaSlicer's own travels and retractions
        return Plate(parts=parts, source="prusaslicer", explicit_travels=True)
    return Plate(parts=parts, source="slicer")


def _grow_footprints(footprints, plate: Plate, offsets=None, real=None):
    """Support material (PrusaSlicer's and ours: whole grid cells, a base flange on the bed) and
    an external slicer's skirt may reach beyond the layout's footprints: sequence and verify
    against the union of both (convex hull), and say by how much. ``offsets``: (dx, dy, 0) per
    part when the footprints are those of another layout, the plate's parts moved by them;
    ``real``: the plate's parts' own footprints when already computed."""
    import shapely.affinity

    out, warnings = [], []
    for k, (f, tp) in enumerate(zip(footprints, plate.parts)):
        own = tp.footprint() if real is None else real[k]
        if offsets is not None and not own.is_empty:
            own = shapely.affinity.translate(own, offsets[k][0], offsets[k][1])
        if own.is_empty:
            out.append(f)
            continue
        grown = f.union(own).convex_hull
        reach = f.hausdorff_distance(grown) if not grown.equals(f) else 0.0
        if reach > 0.5:
            warnings.append(f"{tp.name}: the sliced part (support material included) reaches {reach:.1f} mm "
                            f"beyond its layout footprint; if it leaves the bed or touches a neighbour, "
                            f"raise [layout] margin_mm / spacing_mm")
        out.append(grown)
    return out, warnings


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def plan_dict(outcome: PlanOutcome, machine: Machine, names, footprints, plate: Plate, layout=None,
              source: str = "") -> dict:
    s = outcome.schedule
    parts = []
    for k, (n, f) in enumerate(zip(names, footprints)):
        parts.append({"name": n, "footprint": np.round(np.asarray(f.exterior.coords)[:-1], 4).tolist()
                      if f.geom_type == "Polygon" else [], "height_mm": plate.parts[k].height_mm,
                      "time_s": s.part_s[k], "extruded_mm": plate.parts[k].extruded_mm,
                      "layers": len(plate.parts[k].layers)})
    comparison = {}
    for k, v in outcome.candidates.items():
        comparison[k] = v.summary() if isinstance(v, Schedule) else _candidate_row(v)
    results = []
    if layout is not None:
        for r, part in zip(layout.results, layout.result_parts):
            d = r.to_dict()
            if part:
                d["part"] = part
            results.append(d)
    results.extend(r.to_dict() for r in outcome.results)
    return {
        "source": source, "machine": machine.name,
        "bed": {"x_mm": machine.bed.x_mm, "y_mm": machine.bed.y_mm},
        "strategy": {"name": s.strategy, "label": s.label, "band_height_mm": s.band_height_mm,
                     "band_heights_mm": s.band_tops_mm, "reason": outcome.reason,
                     "layout": layout.strategy.to_dict() if layout is not None else None},
        "band_heights_mm": s.band_tops_mm,
        "print_time_s": s.print_s, "cooling_s": s.cooling_s, "travel_s": s.travel_s,
        "transition_time_s": s.transition_s, "transitions": s.transitions, "total_time_s": s.total_s,
        "parts": parts, "comparison": comparison, "results": results,
        "verdict": outcome.verdict.to_dict() if outcome.verdict is not None else None,
        "estimate": outcome.estimate, "stage_time_s": outcome.stage_s, "stage_cpu_s": outcome.stage_cpu_s,
        "run_log": outcome.driver.to_dict() if outcome.driver is not None else None,
        "layout": layout.to_dict() if layout is not None else None,
    }


def _write_outputs(out_dir: Path, outcome: PlanOutcome, data: dict, plate: Plate, machine: Machine,
                   footprints, names, layout=None, report=None) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "plate.gcode").write_text(outcome.gcode)
    (out_dir / "plan.json").write_text(json.dumps(data, indent=1, default=_json_default))
    if report is not None:
        report(out_dir / "report.html", data, outcome, plate, machine, footprints, names, layout)


def _offsets(src, dst) -> list[tuple[float, float, float]]:
    """How far each part of layout ``src`` moves to its place in layout ``dst`` (x, y, 0)."""
    out = []
    for a, b in zip(src.parts, dst.parts):
        d = b.transform[:3, 3] - a.transform[:3, 3]
        out.append((float(d[0]), float(d[1]), 0.0))
    return out


def _moved_plate(plate: Plate, src, dst) -> Plate:
    """The sliced plate of layout ``src`` moved to layout ``dst``: the same parts, each translated
    by the difference of its placements (the orientation is shared, only the packing differs)."""
    parts = []
    for tp, d in zip(plate.parts, _offsets(src, dst)):
        moved = tp.translated(d[0], d[1], d[2])
        moved.name = tp.name
        parts.append(moved)
    import dataclasses

    return dataclasses.replace(plate, parts=parts)


def _layout_order(layout):
    """The print order the sequential pack stage chose with a one-by-one layout's positions (the
    plate has parts above a head box), else None."""
    s = layout.strategy
    ok = s.name == "sequential" and s.column_gap_mm is not None and len(s.order) == len(layout.parts)
    return tuple(s.order) if ok else None


def layout_spacing_mm(layout, spacing_mm: float) -> list[float]:
    """The least part-to-part gap (x, y) the layout's collision regions keep: spacing plus twice
    the head growth of the strategy it was packed for."""
    g = layout.strategy.growth_mm
    return [float(spacing_mm + 2 * g[0]), float(spacing_mm + 2 * g[1])]


_SCORING: tuple = ()   # what forked schedule-building workers read (inherited memory, not pickled)


def _placement_key(lay) -> bytes:
    """What a layout's schedules depend on besides the job: its parts' placements and
    footprints (layouts that share one packing have the same)."""
    return b"".join(np.ascontiguousarray(p.transform, dtype=float).tobytes()
                    + np.ascontiguousarray(p.footprint, dtype=float).tobytes() for p in lay.parts)


def _task_cost(timings, z, name: str, dz) -> float:
    """A rough count of the fast TSP evaluations a strategy's schedules take (for handing the
    heaviest to the workers first): one per layer height by layers; bands: one, or the band
    orders' programme over several bands (the first band's candidate ends, then a beam of 8)."""
    n = len(z)
    if name == "layer":
        return float(len({round(float(v), 4) for zk in z for v in zk}))
    if name == "layer bound":       # a few moves' times per layer, no ordering
        return float(len({round(float(v), 4) for zk in z for v in zk})) / 8
    if name == "band" and dz:
        top = max((float(zk.max()) for zk in z if len(zk)), default=0.0)
        nb = int(np.ceil(top / dz - 1e-9))
        return 1.0 if nb <= 1 else float(n + 8 * n * max(nb - 2, 0) + 8)
    return 0.5


def _build_task(i: int):
    """The schedules of task ``i`` of :data:`_SCORING` (one strategy and band height on one
    placement) and the memo they filled."""
    placements, tasks, machine, plan, ms, heights = _SCORING
    key, name, dz, seq_order = tasks[i]
    timings, z, _, clearance = placements[key]
    if name == "layer bound":
        return layer_lower_bound(timings, z, clearance, machine, ms)
    memo: dict = {}
    return _strategy_schedules(timings, z, clearance, machine, heights, plan, ms, name, dz, seq_order, memo), memo


def _build_pending(i: int):
    return _build_task(i)     # looked up in the worker (the function is not pickled)


def _build_tasks(indices: list, costs: list, workers: int) -> dict:
    """{i: :func:`_build_task` (i)} for the given tasks, in forked processes when ``workers`` >= 2:
    the tasks are independent (each builds its own schedules on a placement), handed out
    heaviest first to whichever worker is free; the answers come back pickled, the same as the
    serial loop's."""
    import multiprocessing

    if workers < 2 or len(indices) < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return {i: _build_task(i) for i in indices}
    from concurrent.futures import ProcessPoolExecutor

    order = sorted(indices, key=lambda i: -costs[i])
    with ProcessPoolExecutor(max_workers=min(workers, len(indices)),
                             mp_context=multiprocessing.get_context("fork")) as ex:
        futures = {i: ex.submit(_build_pending, i) for i in order}
        return {i: futures[i].result() for i in indices}


def _best_layout(layouts, unpacked: dict, plate0: Plate, machine: Machine, job, ms: MoveSettings,
                 workers: int = 0, bound: bool = True):
    """``auto`` over layouts: every schedule on every layout (one per strategy) timed with the same
    model; the layout of the least total time, its plate, its scored schedules (for
    :func:`plan_plate`) and the table of every (layout, strategy) pair.

    Layouts that share one packing (same placements and footprints) share their schedules: a
    strategy and band height is built once per placement, whichever layouts list it (each
    layout still has its own band limit and one-by-one order, so its own list).

    workers : processes building schedules at once (0: one per CPU; 1: no subprocess); the
        answer does not depend on it.
    bound : skip layer by layer when its lower bound exceeds the best total (False: build
        every schedule, for a comparison of them all)."""
    import os

    import shapely

    global _SCORING
    table, best = [], None
    # the layers are timed once, on the first layout's plate; on another layout the same parts
    # are only moved: their timings are moved with them, and the plate is moved for the winner only
    timings0, z = _layer_timings(plate0, machine, ms)
    names = [tp.name for tp in plate0.parts]
    heights = part_heights(plate0)
    real = [tp.footprint() for tp in plate0.parts]
    placements: dict = {}     # key -> (timings, z, grown footprints, Clearance)
    plans = []                # per layout: (key, [(name, why) or (name, dz, task)], seq_order) or why not
    tasks: list = []
    task_of: dict = {}
    for k, lay in enumerate(layouts):
        key = _placement_key(lay)
        if key not in placements:
            # support material and an external slicer's skirt may reach beyond the footprints:
            # grown by the sliced parts (the first layout's, moved with them)
            moved = _offsets(layouts[0], lay)
            fps, _ = _grow_footprints([shapely.Polygon(p.footprint) for p in lay.parts], plate0, moved,
                                      real=real)
            timings = timings0 if k == 0 else [shifted(t, d) for t, d in zip(timings0, moved)]
            placements[key] = (timings, z, fps, Clearance(fps, machine, ms.xy_margin_mm))
        fps = placements[key][2]
        try:
            opts, wanted, seq_order = _options(machine, np.array([f.bounds for f in fps]), names, heights,
                                               job.plan, ms, band_height_mm=lay.strategy.band_height_mm,
                                               z_clearance_mm=job.layout.z_clearance_mm,
                                               prefer_order=_layout_order(lay))
        except StrategyImpossible as exc:
            plans.append(str(exc))
            continue
        items = []
        for name in wanted:
            if isinstance(opts[name], str):
                items.append((name, opts[name]))
                continue
            for dz in opts[name]:
                t = (key, name, dz, tuple(seq_order) if name == "sequential" and seq_order is not None else None)
                if t not in task_of:
                    task_of[t] = len(tasks)
                    tasks.append(t)
                items.append((name, dz, task_of[t]))
        plans.append((key, items, seq_order))
    # layer by layer last: it is built only when its proven lower bound does not exceed the
    # best total of the others (it cannot win then, and its schedule costs the most); the
    # bounds are computed with the others
    bounded = [i for i, t in enumerate(tasks) if t[1] == "layer"] if bound else []
    bound_of = {}
    for i in bounded:
        bound_of[i] = len(tasks)
        tasks.append((tasks[i][0], "layer bound", None, None))
    costs = [_task_cost(placements[t[0]][0], placements[t[0]][1], t[1], t[2]) for t in tasks]
    _SCORING = (placements, [(t[0], t[1], t[2], list(t[3]) if t[3] is not None else None) for t in tasks],
                machine, job.plan, ms, heights)
    workers = workers or os.cpu_count() or 1
    try:
        built = _build_tasks([i for i in range(len(tasks)) if i not in bounded], costs, workers)
        totals = [sch.total_s for i, (out, _) in built.items() if tasks[i][1] != "layer bound" for sch in out]
        best_s = min(totals) if totals else None
        for i in bounded:
            lb, moves = built[bound_of[i]]
            if best_s is not None and lb > best_s * (1 + 1e-9) + 1e-6:
                built[i] = NotBuilt(lb, best_s, moves)
        built.update(_build_tasks([i for i in bounded if i not in built], costs, workers))
    finally:
        _SCORING = ()
    for lay, plan in zip(layouts, plans):
        spacing = layout_spacing_mm(lay, job.layout.spacing_mm)
        if isinstance(plan, str):
            table.append({"layout": lay.strategy.name, "spacing_mm": spacing, "strategy": None,
                          "infeasible": plan})
            continue
        key, items, seq_order = plan
        cands: dict = {}
        memo: dict = {}
        for item in items:
            if len(item) == 2:
                cands[item[0]] = item[1]
                continue
            if isinstance(built[item[2]], NotBuilt):
                cands[item[0]] = built[item[2]]     # the plain layer schedule's label
                continue
            schedules, m = built[item[2]]
            for _, band_costs in m.values():
                for c in band_costs:
                    if getattr(c, "clearance", None) is None:    # unpickled: its placement back
                        c.rebind(placements[key][0], placements[key][3])
            memo.update(m)
            for sch in schedules:
                cands[sch.label] = sch
        rows = []
        for label, v in cands.items():
            if isinstance(v, Schedule):
                rows.append({"layout": lay.strategy.name, "spacing_mm": spacing, "strategy": label,
                             "transitions": v.transitions, "total_time_s": v.total_s})
            else:
                rows.append({"layout": lay.strategy.name, "spacing_mm": spacing, "strategy": label, **_candidate_row(v)})
        table.extend(rows)
        timings, _, _, clearance = placements[key]
        scored = (timings, z, cands, clearance, seq_order, memo)
        for r in rows:
            if "total_time_s" in r and (best is None or r["total_time_s"] < best[0] - 1e-9):
                best = (r["total_time_s"], lay, scored)
    for name, why in unpacked.items():
        table.append({"layout": name, "spacing_mm": None, "strategy": name, "infeasible": why})
    if best is None:
        raise StrategyImpossible("no strategy is possible on any layout: "
                                 + "; ".join(f"{r['layout']} layout: {r['infeasible']}" for r in table))
    _, lay, scored = best
    # the sliced plate stands on the first layout; another packing's winner gets it moved
    same = lay is layouts[0] or _placement_key(lay) == _placement_key(layouts[0])
    plate = plate0 if same else _moved_plate(plate0, layouts[0], lay)
    for r in table:
        r["chosen"] = r["layout"] == lay.strategy.name and r.get("total_time_s") == best[0]
    return lay, plate, scored, table


def run_plan(job, out_dir, *, compare: bool = False, quiet: bool = False, report=None,
             keep: dict | None = None, head_room=None) -> dict:
    """The whole pipeline for a job; returns the plan.json dict.

    ``keep``: a dict filled with what the plan was made of -- ``layout``, ``plate`` (the placed
    parts' PartToolpaths, bed frame), ``outcome``, ``machine``, ``driver`` -- for a caller that
    goes on with the printed plate (the hybrid job carves its parts where they stand).

    ``report``: the writer of ``report.html``, called as ``report(path, data, outcome, plate, machine,
    footprints, names, layout)`` (the commands pass :func:`hybridfab.report.plan_report.write_report`,
    which sits above this layer); None writes no report.

    ``head_room``: the layout's room for the subtractive head ({[[parts]] index: CarvePoses or
    HeadRoomSpec, or a list of them}, :func:`hybridfab.additive.layout.plan_layout`).
    """
    from hybridfab.additive.layout import plan_layout
    from hybridfab.driver import Driver
    from hybridfab.progress import progress

    out = output_dir(out_dir)
    machine = job.load_machine()
    driver = Driver.for_job(job)
    stage_s: dict = {}
    stage_cpu_s: dict = {}
    requested = job.plan.strategy or job.layout.strategy
    ms = move_settings(job.plan, job.slicing)
    table, scored = None, None
    with progress("layout", total=len(job.parts) + 1, quiet=quiet) as adv:
        t0, c0 = time.perf_counter(), cpu_time()
        if requested == "auto" and job.layout.strategy == "auto" and not job.layout.keep_placement:
            from hybridfab.additive.layout import plan_layouts

            layouts, unpacked = plan_layouts(job, progress=adv, driver=driver, head_room=head_room)
        else:
            layouts, unpacked = [plan_layout(job, progress=adv, driver=driver, head_room=head_room)], {}
        stage_s["layout"] = time.perf_counter() - t0
        stage_cpu_s["layout"] = cpu_time() - c0
    with progress("slicing", total=len(layouts[0].parts), quiet=quiet) as adv:
        t0, c0 = time.perf_counter(), cpu_time()
        plate = slice_layout(layouts[0], job.slicing, machine, adv, per_spec=part_settings(job))
        stage_s["slicing"] = time.perf_counter() - t0
        stage_cpu_s["slicing"] = cpu_time() - c0
    layout = layouts[0]
    if len(layouts) > 1 or unpacked:
        t0, c0 = time.perf_counter(), cpu_time()
        layout, plate, scored, table = _best_layout(layouts, unpacked, plate, machine, job, ms, bound=not compare)
        stage_s["layout_choice"] = time.perf_counter() - t0
        stage_cpu_s["layout_choice"] = cpu_time() - c0
    import shapely

    names = [tp.name for tp in plate.parts]
    footprints = [shapely.Polygon(p.footprint) for p in layout.parts]
    footprints, slice_warnings = _grow_footprints(footprints, plate)
    heights = part_heights(plate)
    with progress("plan", total=6, quiet=quiet) as adv:
        outcome = plan_plate(plate, machine, footprints, names, heights, job.plan, ms, requested=requested,
                             compare=compare, band_height_mm=layout.strategy.band_height_mm,
                             z_clearance_mm=job.layout.z_clearance_mm, advance=adv, stage_s=stage_s,
                             driver=driver, scored=scored, prefer_order=_layout_order(layout),
                             stage_cpu_s=stage_cpu_s)
    if table is not None:
        outcome.reason = (f"auto over {len(layouts)} layout{'s' if len(layouts) != 1 else ''} "
                          f"(one per strategy, each spaced for its own collision regions): "
                          f"least total time on the {layout.strategy.name} layout; " + outcome.reason)
    t0, c0 = time.perf_counter(), cpu_time()
    data = plan_dict(outcome, machine, names, footprints, plate, layout, source=job.path)
    data["slicing"] = slicing_record(job)
    if table is not None:
        data["strategy"]["reason"] = outcome.reason
        data["auto_table"] = table
    data["warnings"] = (list(layout.warnings) + [f"{tp.name}: {w}" for tp in plate.parts for w in tp.warnings]
                        + list(plate.warnings) + slice_warnings)
    _write_outputs(out, outcome, data, plate, machine, footprints, names, layout, report)
    stage_s["outputs"] = time.perf_counter() - t0
    stage_cpu_s["outputs"] = cpu_time() - c0
    if keep is not None:
        keep.update(layout=layout, plate=plate, outcome=outcome, machine=machine, driver=driver,
                    footprints=footprints, names=names)
    return data


def run_resequence(gcode_path, machine: Machine, out_dir, *, strategy: str = "band", plan: PlanSettings | None = None,
                   compare: bool = False, quiet: bool = False, report=None) -> dict:
    """Re-order an external slicer's multi-part G-code; returns the plan.json dict (``report``: as
    for :func:`run_plan`)."""
    from hybridfab.additive.gcode_import import import_gcode
    from hybridfab.gcode.parser import line_numbers, parse_file, refuse_unreadable
    from hybridfab.progress import progress

    plan = plan or PlanSettings()
    out = output_dir(out_dir)
    p = Path(gcode_path)
    if not p.is_file():
        raise missing_file(p, "G-code file")
    stage_s: dict = {}
    stage_cpu_s: dict = {}
    t0, c0 = time.perf_counter(), cpu_time()
    parsed = parse_file(p)
    refuse_unreadable(parsed, p, "resequencing")
    odd = parsed.not_modelled
    if odd:
        # blocks are rebuilt from the modelled moves: a command outside the model would be lost
        raise UserError(f"{p}: {len(odd)} line(s) not understood ({line_numbers(odd)}, first: "
                        f"{odd[0].text.strip()[:40]!r}); resequencing would drop them, so it stops: "
                        f"remove them or move them to the start or end code")
    plate = import_gcode(parsed, name=str(p))
    stage_s["import"] = time.perf_counter() - t0
    stage_cpu_s["import"] = cpu_time() - c0
    from hybridfab.gcode.plan_writer import slicer_states

    states = slicer_states(plate)      # by layer object: still right after parts are left out
    dropped = [part.name for part in plate.parts if part.extruded_mm <= 0]
    plate.parts = [part for part in plate.parts if part.extruded_mm > 0]
    if len(plate.parts) < 1:
        raise UserError(f"{p}: no printed part found")
    warnings = list(plate.warnings) + [f"{n}: no extrusion, left out of the plan" for n in dropped]
    plate.sequence = None
    names = [part.name for part in plate.parts]
    footprints = [part.footprint() for part in plate.parts]
    heights = [part.height_mm for part in plate.parts]
    ms = move_settings(plan, None, machine)
    with progress("resequence", total=6, quiet=quiet) as adv:
        outcome = plan_plate(plate, machine, footprints, names, heights, plan, ms, requested=strategy,
                             compare=compare, advance=adv, stage_s=stage_s, states=states,
                             stage_cpu_s=stage_cpu_s)
    data = plan_dict(outcome, machine, names, footprints, plate, None, source=str(p))
    data["warnings"] = warnings + [f"{tp.name}: {w}" for tp in plate.parts for w in tp.warnings]
    _write_outputs(out, outcome, data, plate, machine, footprints, names, None, report)
    return data


__all__ = ["Island", "Layer", "PlanOutcome", "StrategyImpossible", "plan_plate", "run_plan", "run_resequence", "slice_layout"]
