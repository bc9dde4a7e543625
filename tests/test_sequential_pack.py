"""The one-by-one pack stage: positions and print order chosen together, every ordered pair's
clearance from the head boxes, the open path minimised; CP-SAT exact with a bound and the column
heuristic behind one Result; proven infeasibility names the parts and the box."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formulations.errors import Unsupported
from formulations.pack.sequential import ClearanceBox, SequentialLayout, SequentialPackProblem
from hybridfab.additive.strategy import pair_conflict
from hybridfab.machine import HeadBox, load_machine
from solvers import SolveOptions, Status, get_solver, solvers_for
from tests.conformance import check_conformance

DESKTOP = load_machine("desktop")
#: the desktop head: the extruder +-20 mm from the tip up, the gantry spanning X, y -20..20 from 20 mm
BOXES = tuple(ClearanceBox(b.name, b.z_min_mm, b.x_min_mm, b.x_max_mm, b.y_min_mm, b.y_max_mm, b.spans_x)
              for b in DESKTOP.head.boxes)


def plate(sizes, heights, **kw) -> SequentialPackProblem:
    kw.setdefault("edge_mm", 1.0)
    return SequentialPackProblem(np.asarray(sizes, float), np.asarray(heights, float), BOXES, **kw)


TWO_TOWERS = plate([[34, 34]] * 2, [100, 100])                     # optimum: 34 + 21 mm apart in Y
MIXED = plate([[34, 34]] * 5, [100, 10, 100, 10, 100])             # optimum: 4 moves of 55 mm
MIXED_LINF = plate([[20, 30], [25, 15], [16, 16]], [40, 12, 24], cost="chebyshev", spacing_mm=3)


def head_boxes(problem):
    return tuple(HeadBox(b.name, b.z_min_mm, b.x_min_mm, b.x_max_mm, b.y_min_mm, b.y_max_mm, b.spans_x)
                 for b in problem.boxes)


def check_by_the_strategy_rule(problem: SequentialPackProblem, sol: SequentialLayout):
    """The placement by the strategy stage's own pairwise rule: inside the bed, apart, and no box
    reaching a finished part while a later one is printed."""
    r = sol.rects(problem.sizes)
    e = problem.edge_mm
    assert np.all(r[:, :2] >= e - 1e-6) and np.all(r[:, 2] <= problem.bed_mm[0] - e + 1e-6)
    assert np.all(r[:, 3] <= problem.bed_mm[1] - e + 1e-6)
    for i in range(problem.n):
        for j in range(i + 1, problem.n):
            gx = max(r[j, 0] - r[i, 2], r[i, 0] - r[j, 2])
            gy = max(r[j, 1] - r[i, 3], r[i, 1] - r[j, 3])
            assert max(gx, gy) >= problem.gap_mm - 1e-6, (i, j, gx, gy)
    boxes = head_boxes(problem)
    order = list(sol.order)
    for a, i in enumerate(order):
        for j in order[a + 1:]:
            hit = pair_conflict(i, j, problem.heights, r, boxes, z_clearance_mm=problem.z_clearance_mm,
                                margin_mm=problem.margin_mm)
            assert hit is None, f"{hit.name} reaches {i} while {j} is printed"


@pytest.mark.parametrize("name", solvers_for("sequential"))
def test_conformance(name):
    check_conformance("sequential", name, TWO_TOWERS, time_limit_s=3.0, known_optimum=55.0, slack_s=4.0)
    check_conformance("sequential", name, MIXED, time_limit_s=3.0, known_optimum=220.0, slack_s=4.0)
    if solver_supports(name, MIXED_LINF):
        check_conformance("sequential", name, MIXED_LINF, time_limit_s=3.0, slack_s=4.0)


def solver_supports(name, problem) -> bool:
    from solvers import solver_class

    return solver_class("sequential", name).supports_cost(problem.cost_kind())


def test_cpsat_proves_the_two_tower_optimum_along_y():
    r = get_solver("sequential", "cpsat").solve(TWO_TOWERS, SolveOptions(time_limit_s=10))
    assert r.status == Status.OPTIMAL and r.objective == pytest.approx(55.0) and r.bound == pytest.approx(55.0)
    assert r.extra["model_exact"] is True and r.stop_reason == "proven"
    c = r.solution.centres
    assert c[0, 0] == pytest.approx(c[1, 0]) and abs(c[0, 1] - c[1, 1]) == pytest.approx(55.0)
    check_by_the_strategy_rule(TWO_TOWERS, r.solution)
    # the short parts go first, beside each other; the tall ones stand apart along Y
    r = get_solver("sequential", "cpsat").solve(MIXED, SolveOptions(time_limit_s=10))
    assert r.status == Status.OPTIMAL and r.objective == pytest.approx(220.0)
    assert set(r.solution.order[:2]) == {1, 3}
    check_by_the_strategy_rule(MIXED, r.solution)


def test_the_independent_check_catches_a_part_in_the_gantry_band():
    p = TWO_TOWERS
    side_by_side = SequentialLayout(np.array([[30.0, 60.0], [200.0, 60.0]]), (0, 1))
    v = p.violations(side_by_side)
    assert len(v) == 1 and "head box 'gantry' reaches #0" in v[0]
    r = side_by_side.rects(p.sizes)
    assert pair_conflict(0, 1, p.heights, r, head_boxes(p)).name == "gantry"
    # 55 mm apart in Y: clean; 54 mm: the gantry (20 mm + 1 mm margin) reaches the first
    assert p.violations(SequentialLayout(np.array([[30.0, 30.0], [200.0, 85.0]]), (0, 1))) == []
    assert "gantry" in p.violations(SequentialLayout(np.array([[30.0, 30.0], [200.0, 84.0]]), (0, 1)))[0]
    # a short first part beside the next is safe; not the other way round
    q = plate([[34, 34]] * 2, [10, 100])
    beside = np.array([[30.0, 60.0], [200.0, 60.0]])
    assert q.violations(SequentialLayout(beside, (0, 1))) == []
    assert "gantry" in q.violations(SequentialLayout(beside, (1, 0)))[0]
    assert q.violations(SequentialLayout(beside, (1, 1)))[0].startswith("the order must be a permutation")


def test_an_inseparable_pair_is_proven_and_named():
    shallow = plate([[34, 34]] * 2, [100, 90], bed_mm=(250, 80), names=("left", "right"))
    r = get_solver("sequential", "cpsat").solve(shallow, SolveOptions(time_limit_s=5))
    assert r.status == Status.INFEASIBLE and r.stop_reason == "proven"
    assert "left and right cannot be separated on this bed in either order: head box 'gantry'" in r.log
    assert r.extra["core"] == ["left", "right"] and r.extra["boxes"] == ["gantry"]
    assert get_solver("sequential", "column").solve(shallow, SolveOptions(time_limit_s=5)).status == Status.NO_SOLUTION


def test_a_plate_of_separable_pairs_that_does_not_fit_names_the_smallest_core():
    # every pair fits along Y (34.3 + 21 + 34.3 mm), five do not (5 x 34.3 + 4 x 21 > 208): the
    # sizes are off the grid, so the proof comes from the model rounded down
    p = plate([[34.3, 34.3]] * 6, [100] * 6, names=tuple(f"tower {k}" for k in range(1, 7)))
    assert all(p.pair_separable(i, j) is None for i in range(6) for j in range(i + 1, 6))
    r = get_solver("sequential", "cpsat").solve(p, SolveOptions(time_limit_s=10))
    assert r.status == Status.INFEASIBLE and r.stop_reason == "proven" and r.extra["model_exact"] is False
    assert len(r.extra["core"]) == 5 and r.extra["boxes"] == ["gantry"]
    assert "head box 'gantry'" in r.log and "must stand apart along Y by 21 mm" in r.log
    # four fit: solved, in a column along Y
    r4 = get_solver("sequential", "cpsat").solve(p.subset(range(4)), SolveOptions(time_limit_s=10))
    assert r4.status.has_solution
    check_by_the_strategy_rule(p.subset(range(4)), r4.solution)


def test_infeasible_on_the_grid_is_not_called_infeasible():
    # 34.5 + 21 + 34.5 = 90 mm: fits the 92 mm bed (1 mm edges) exactly, not with sizes rounded
    # up to the 1 mm grid; CP-SAT says so, a finer grid solves it, and so does the heuristic
    p = plate([[34.5, 34.5]] * 2, [100, 100], bed_mm=(250, 92))
    r = get_solver("sequential", "cpsat").solve(p, SolveOptions(time_limit_s=5))
    assert r.status == Status.NO_SOLUTION and r.stop_reason == "grid" and "finer grid_mm" in r.log
    r2 = get_solver("sequential", "cpsat").solve(p, SolveOptions(time_limit_s=5, backend={"grid_mm": 0.5}))
    assert r2.status == Status.OPTIMAL and r2.objective == pytest.approx(55.5)
    assert get_solver("sequential", "column").solve(p, SolveOptions()).status == Status.FEASIBLE


def test_cpsat_refuses_a_metric_it_cannot_encode_and_the_time_limit_holds():
    with pytest.raises(Unsupported, match="sequential/cpsat cannot minimise a 'euclidean' cost"):
        get_solver("sequential", "cpsat").solve(plate([[20, 20]] * 2, [30, 30], cost="euclidean"))
    rng = np.random.default_rng(4)
    p = plate(rng.uniform(12, 22, (9, 2)).round(), rng.choice([10.0, 60.0], 9), spacing_mm=2)
    r = get_solver("sequential", "cpsat").solve(p, SolveOptions(time_limit_s=0.8))
    assert r.wall_time_s <= 0.8 + 1.0
    if r.status == Status.FEASIBLE:
        assert r.bound is not None and r.bound <= r.objective and r.stop_reason != "proven"
    if r.status.has_solution:
        check_by_the_strategy_rule(p, r.solution)


@st.composite
def plates(draw):
    n = draw(st.integers(2, 4))
    sizes = [[draw(st.floats(8, 40)), draw(st.floats(8, 40))] for _ in range(n)]
    heights = [draw(st.sampled_from([5.0, 15.0, 25.0, 60.0, 100.0])) for _ in range(n)]
    bed = (draw(st.floats(120, 250)), draw(st.floats(90, 210)))
    return plate(sizes, heights, bed_mm=bed, spacing_mm=draw(st.sampled_from([0.0, 3.0])),
                 cost=draw(st.sampled_from(["manhattan", "chebyshev"])))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plates())
def test_every_answer_passes_the_strategy_stages_pairwise_rule(p):
    for name in solvers_for("sequential"):
        r = get_solver("sequential", name).solve(p, SolveOptions(time_limit_s=1.0))
        if r.status.has_solution:
            assert p.violations(r.solution) == []
            check_by_the_strategy_rule(p, r.solution)
        if r.status == Status.INFEASIBLE:
            # proven: the heuristic cannot have found a placement either
            h = get_solver("sequential", "column").solve(p, SolveOptions())
            assert not h.status.has_solution


def test_the_job_names_the_sequential_chain(tmp_path):
    from pathlib import Path

    from hybridfab.additive.layout import plan_layout
    from hybridfab.config.job import load_job

    src = Path(__file__).parents[1] / "examples" / "layout" / "two_towers.toml"
    text = src.read_text().replace('mesh = "', f'mesh = "{src.parent}/')
    (tmp_path / "job.toml").write_text(text + '\n[solvers]\nsequential = "column"\n')
    lay = plan_layout(load_job(tmp_path / "job.toml"))
    calls = [c for c in lay.driver.log.calls if c.key == "sequential"]
    assert len(calls) == 1 and calls[0].chosen.solver == "column" and lay.strategy.name == "sequential"
    assert lay.tour == list(lay.strategy.order)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.tuples(st.integers(5, 60), st.integers(5, 60)), st.tuples(st.integers(5, 60), st.integers(5, 60)),
       st.sampled_from([5.0, 30.0]), st.sampled_from([5.0, 30.0]), st.integers(40, 160), st.integers(40, 160),
       st.integers(0, 40))
def test_the_closed_form_pair_check_agrees_with_cpsat(a, b, ha, hb, bx, by, reach):
    """Two parts alone: the closed-form verdict (used to call a plate infeasible before any
    search) is CP-SAT's on integer data, where the model is exact."""
    from solvers.sequential_cpsat import _infeasible

    boxes = (ClearanceBox("carriage", 0, -reach, reach // 2, -reach // 2, reach),
             ClearanceBox("gantry", 20, y_min_mm=-20, y_max_mm=10, spans_x=True))
    p = SequentialPackProblem(np.array([a, b], float), [ha, hb], boxes, bed_mm=(bx, by))
    verdict = p.pair_separable(0, 1)
    proof = _infeasible(p, 1.0, SolveOptions(), {}, 5.0)
    assert proof is (verdict is not None), (verdict, proof)


def test_cpsat_never_returns_worse_than_its_start_and_checks_it():
    from solvers import InvalidOptions

    start = SequentialLayout(np.array([[18.0, 18.0], [18.0, 80.0]]), (0, 1))     # valid, 62 mm
    r = get_solver("sequential", "cpsat").solve(TWO_TOWERS, SolveOptions(time_limit_s=5, backend={"hint": start}))
    assert r.status == Status.OPTIMAL and r.objective == pytest.approx(55.0)
    with pytest.raises(InvalidOptions, match="hint must be a SequentialLayout"):
        get_solver("sequential", "cpsat").solve(TWO_TOWERS, SolveOptions(backend={"hint": [[0, 0], [1, 1]]}))
    assert "clearance_ordered_pair_boxes" in MIXED.describe()["constraints"]
    assert MIXED.describe()["cost_kind"] == "manhattan"


def test_a_part_larger_than_the_bed_is_named():
    for sizes in ([[300, 20]], [[20, 20], [20, 300]]):
        p = plate(sizes, [50.0] * len(sizes), names=tuple(f"p{k}" for k in range(len(sizes))))
        r = get_solver("sequential", "cpsat").solve(p, SolveOptions(time_limit_s=2))
        big = f"p{len(sizes) - 1}"
        assert r.status == Status.INFEASIBLE and r.extra["core"] == [big] and f"{big} (" in r.log
        assert "does not fit on the bed" in r.log
    one = plate([[30, 20]], [50.0])
    r = get_solver("sequential", "cpsat").solve(one, SolveOptions(time_limit_s=2))
    assert r.status == Status.OPTIMAL and r.objective == 0.0 and one.violations(r.solution) == []
