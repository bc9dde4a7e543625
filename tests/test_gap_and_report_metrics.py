"""The one gap definition and the report's measures (SGM, virtual best, primal integral,
profiles over objective ratio), checked on hand-made rows with values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formulations.flatten.bounds import angle_defect_bound
from formulations.gap import certified_gap, gap, reference
from hybridfab.report.bench_analysis import VBS, analyse, primal_integral, sgm_shift, shifted_geomean
from solvers import Result, SolveOptions, Status, get_solver


def test_gap_definition():
    assert gap(110, 100) == pytest.approx(10 / 110)
    assert gap(100, 110) == pytest.approx(-10 / 110)         # the reference was no bound
    assert gap(0.0, 0.0) == 0.0 and gap(5.0, 0.0) == 1.0 and gap(-1.0, 1.0) == -1.0
    assert gap(1.0 + 1e-9, 1.0) == 0.0                        # below NOISE: numerical noise
    assert gap(None, 1.0) is None and gap(1.0, None) is None and gap(math.inf, 1.0) is None
    # Result.gap is the same function (answer against its own bound)
    assert Result("tsp", "x", Status.FEASIBLE, objective=110.0, bound=100.0).gap == gap(110, 100)


def test_reference_rule():
    assert reference(7.0, [5.0], [8.0]) == (7.0, "optimum")
    assert reference(None, [5.0, 6.0], [9.0, 8.0]) == (8.0, "best found")
    assert reference(None, [5.0, 6.0], [None]) == (6.0, "bound")
    assert reference(None, [], []) == (None, "none")
    assert certified_gap(8.0, [5.0, 6.0, None]) == pytest.approx(2 / 8)


def test_sgm_shift_and_timeouts_at_the_limit():
    assert sgm_shift(3600) == pytest.approx(10.0)             # Mittelmann's 10 s at one hour
    assert sgm_shift(36) == pytest.approx(0.1)
    assert shifted_geomean([1.0, 4.0], 0.0) == pytest.approx(2.0)
    assert shifted_geomean([0.0, 0.0], 10.0) == pytest.approx(0.0)
    assert shifted_geomean([], 1.0) is None


def test_primal_integral_by_hand():
    # reference 100; nothing until t=1 (gap 1), 200 until t=2 (gap 0.5), 100 after (gap 0); horizon 4
    assert primal_integral([(1.0, 200.0), (2.0, 100.0)], 100.0, 2.5, 100.0, 4.0) == pytest.approx(1.5)
    # stops at t=2 with 200: its final gap (0.5) runs to the horizon
    assert primal_integral([(1.0, 200.0)], 200.0, 2.0, 100.0, 4.0) == pytest.approx(1.0 + 0.5 * 3)
    assert primal_integral([], None, 3.0, 100.0, 3.0) == pytest.approx(3.0)   # never a solution
    assert primal_integral([(0.0, 1.0)], 1.0, 1.0, None, 1.0) is None


def _row(inst, label, obj, t, status="feasible", exact=False, bound=None, stop="converged", hist=None, seed=0):
    return {"stage": "tsp", "instance": inst, "label": label, "solver": label, "seed": seed, "rep": 0,
            "status": status, "objective": obj, "bound": bound, "exact": exact,
            "bound_kind": "proven" if exact else "", "wall_time_s": t, "stop_reason": stop,
            "history": hist if hist is not None else ([[t, obj]] if obj is not None else []),
            "options": {"time_limit_s": 10.0}, "known_optimum": None, "budget": "time"}


def test_vbs_sgm_and_solved_counts_from_rows():
    rows = [_row("a", "exact", 100.0, 2.0, "optimal", True, 100.0, "proven"),
            _row("a", "heur", 101.0, 0.5),
            _row("b", "exact", 210.0, 10.0, "feasible", True, 190.0, "time_limit"),
            _row("b", "heur", 200.0, 1.0)]
    sr = analyse(rows)[0]
    assert sr.refs["a"].value == 100.0 and sr.refs["b"].value == 200.0 and sr.refs["b"].kind == "best found"
    assert sr.refs["a"].kind == "proven optimum"           # the best found meets the proven bound
    assert sr.refs["b"].best_bound == 190.0
    assert sr.instance_counts() == {"instances": 2, "with a solution": 2, "proven optimal": 1}
    ex, he, vb = sr.summary("exact"), sr.summary("heur"), sr.summary(VBS)
    shift = sgm_shift(10.0)
    assert ex["sgm_time_s"] == pytest.approx(math.sqrt((2 + shift) * (10 + shift)) - shift)
    assert ex["solved"] == 1 and he["solved"] == 1 and vb["solved"] == 2
    # virtual best: 'a' solved fastest by exact (heur is 1 % off), 'b' by heur
    assert vb["sgm_time_s"] == pytest.approx(math.sqrt((2 + shift) * (1 + shift)) - shift)
    assert vb["max_gap"] == 0.0
    assert he["certified_gap"] == pytest.approx(np.median([gap(101, 100), gap(200, 190)]))
    ratios = sr.ratio_profile()
    assert ratios["heur"] == pytest.approx([1.0, 101 / 100])
    assert ratios["exact"] == pytest.approx([1.0, 210 / 200])
    assert [r["instance"] for r in sr.machine_dependent()] == ["b"]


def test_flatten_bound_is_below_every_answer_and_zero_when_developable():
    from hybridfab.benchmarks.study.gen_flatten import cylinder_strip, hemisphere, sphere_cap

    assert angle_defect_bound(cylinder_strip(0).problem) == pytest.approx(0.0, abs=1e-20)
    for inst in (hemisphere(0, radius_mm=20.0), sphere_cap(0, n_rings=4, n_per_ring=12),
                 cylinder_strip(1, noise_rel=0.05, n_along=6, n_around=6)):
        p = inst.problem
        b = angle_defect_bound(p)
        assert b > 0
        for name in ("lscm", "arap", "ipopt"):
            res = get_solver("flatten", name).solve(p, SolveOptions(time_limit_s=20))
            if res.status.has_solution:
                assert res.bound == pytest.approx(b) and b <= res.objective, name


def test_flatten_bound_on_one_star_is_below_the_star_optimum():
    """A single interior vertex (a pyramid fan): the bound is below what IPOPT reaches."""
    from formulations.flatten import FlattenProblem

    k, h = 6, 0.6
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    v = np.vstack([[0, 0, h], np.c_[np.cos(ang), np.sin(ang), np.zeros(k)]])
    f = np.array([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)])
    p = FlattenProblem(v, f)
    b = angle_defect_bound(p)
    res = get_solver("flatten", "ipopt").solve(p, SolveOptions(time_limit_s=20))
    assert 0 < b <= res.objective


def test_same_path_bound_certifies_toppra_only_on_the_same_grid():
    def tr(solver, obj, bound, kind, path, peers=()):
        r = _row("t", solver, obj, 0.1, bound=bound)
        r.update({"stage": "transition", "bound_kind": kind,
                  "extra": {"path_options": path, **({"same_path_as": list(peers)} if peers else {})}})
        return r

    rows = [tr("socp", 1.0, 0.99999, "same-path", {}), tr("toppra", 1.00001, None, "proven", {}, ("socp",)),
            tr("socp", 1.1, 1.09, "same-path", {"h0_mm": 0.1}), tr("closed_form", 1.5, None, "", {})]
    rows[2]["label"] = "socp-coarse"
    sr = analyse(rows)[0]
    top = next(r for r in sr.rows if r["solver"] == "toppra")
    assert sr.certified_gap(top) == pytest.approx(gap(1.00001, 0.99999))   # not the coarse grid's 1.09
    cf = next(r for r in sr.rows if r["solver"] == "closed_form")
    assert sr.certified_gap(cf) is None                                    # a different path: no bound
