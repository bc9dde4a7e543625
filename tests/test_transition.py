"""The transition stage: problem checker, rounded path, stop / closed_form / toppra / socp."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formulations.errors import InvalidProblem
from formulations.transition import (
    LineArcPath,
    TimedPath,
    TransitionProblem,
    closed_form_time,
    lift_travel_time_batch,
    rest_to_rest_time,
    retract_time,
    stop_time_batch,
    transition_waypoints,
)
from formulations.transition.problem import _point_polyline_distance
from solvers import InvalidOptions, SolveOptions, Status, get_solver, is_available, solver_class, solvers_for
from tests.conformance import check_conformance

VMAX = (300.0, 300.0, 12.0, 120.0)
AMAX = (3000.0, 3000.0, 200.0, 1250.0)
HOP = 0.4


def random_transition(rng, deviation_mm=0.0, z0=10.0):
    """The reference random set of transitions: start on a 200 x 200 bed, hop 0.4 mm, 1-3 corners turning 20-150°,
    XY length 50-200 mm, retract 0.8 mm at 35 mm/s."""
    k = int(rng.integers(1, 4))
    total = rng.uniform(50, 200)
    lengths = rng.dirichlet(np.ones(k + 1)) * total
    heading = rng.uniform(0, 2 * np.pi)
    p = rng.uniform(0, 200, 2)
    pts = [p]
    for i, L in enumerate(lengths):
        if i:
            heading += np.radians(rng.uniform(20, 150)) * rng.choice([-1, 1])
        p = p + L * np.array([np.cos(heading), np.sin(heading)])
        pts.append(p)
    pts = np.array(pts)
    w = transition_waypoints([*pts[0], z0], [*pts[-1], z0], z0 + HOP, via=pts[1:-1])
    return TransitionProblem(w, VMAX, AMAX, deviation_mm=deviation_mm, z_safe_mm=z0 + HOP,
                             retract_mm=0.8, retract_speed_mm_s=35.0)


def solve(name, problem, **backend):
    return get_solver("transition", name).solve(problem, SolveOptions(time_limit_s=20, backend=backend))


STRAIGHT = TransitionProblem([[0, 0, 0.2], [80, 40, 0.2]], VMAX, AMAX)
CORNERED = TransitionProblem(transition_waypoints([10, 10, 5], [120, 90, 5], 6.0, via=[[60, 20], [100, 80]]),
                             VMAX, AMAX, deviation_mm=0.2, z_safe_mm=6.0, retract_mm=0.8)


# -- closed forms --------------------------------------------------------------------------------
def test_closed_forms_by_hand():
    # 100 mm at 300 mm/s, 3000 mm/s^2: 0.1 s to reach speed over 15 mm, 70 mm cruise -> 13/30 s
    assert closed_form_time(100, 0, 300, 3000) == pytest.approx(13 / 30)
    assert rest_to_rest_time(100, 300, 3000) == pytest.approx(13 / 30)
    # 10 mm is a triangle: 2 sqrt(L / a)
    assert rest_to_rest_time(10, 300, 3000) == pytest.approx(2 * np.sqrt(10 / 3000))
    assert closed_form_time(10, 0, 300, 3000) == pytest.approx(2 * np.sqrt(10 / 3000))
    # starting and ending at v_motion is faster
    assert closed_form_time(100, 50, 300, 3000) < closed_form_time(100, 0, 300, 3000)
    # 0.8 mm at 35 mm/s, 1250 mm/s^2 is a triangle (0.49 mm to reach 35): 2 sqrt(0.8/1250)
    assert retract_time(0.8, 35, 1250) == pytest.approx(2 * np.sqrt(0.8 / 1250))


def test_stop_batch_matches_solver_and_lift_travel():
    rng = np.random.default_rng(3)
    probs = [random_transition(rng) for _ in range(8)]
    e = 2 * retract_time(0.8, 35, 1250)
    for p in probs:
        batch = stop_time_batch(p.waypoints[None], p.vmax_mm_s[:3], p.amax_mm_s2[:3], extra_s=e)[0]
        assert batch == pytest.approx(solve("stop", p).objective, rel=1e-12)
    s = rng.uniform(0, 200, (50, 3))
    t = rng.uniform(0, 200, (50, 3))
    zs = rng.uniform(0, 250, 50)
    direct = lift_travel_time_batch(s, t, zs, VMAX[:3], AMAX[:3], 150.0, 1500.0)
    for i in range(50):
        w = transition_waypoints(s[i], t[i], zs[i])
        pad = np.vstack([w, np.repeat(w[-1:], 4 - len(w), axis=0)])
        assert direct[i] == pytest.approx(stop_time_batch(pad, VMAX[:3], AMAX[:3], 150.0, 1500.0)[0])


def test_stop_batch_throughput():
    rng = np.random.default_rng(0)
    w = rng.uniform(0, 200, (100_000, 6, 3))
    elapsed = []
    for _ in range(3):  # best of three: a loaded CI machine must not fail a vectorisation check
        t0 = time.perf_counter()
        out = stop_time_batch(w, VMAX[:3], AMAX[:3], 150.0, 1500.0)
        elapsed.append(time.perf_counter() - t0)
    assert out.shape == (100_000,) and np.all(out > 0)
    # a per-transition Python loop takes well over 5 s here; the real figure is in bench/
    assert min(elapsed) < 5.0, f"100k transitions took {min(elapsed):.2f} s"


# -- the rounded path ---------------------------------------------------------------------------
@st.composite
def polylines(draw):
    n = draw(st.integers(3, 6))
    turns = draw(st.lists(st.floats(0.1, 2.8), min_size=n - 2, max_size=n - 2))
    lengths = draw(st.lists(st.floats(1.0, 100.0), min_size=n - 1, max_size=n - 1))
    climb = draw(st.lists(st.floats(-0.5, 0.5), min_size=n - 1, max_size=n - 1))
    heading, p, pts = 0.0, np.zeros(3), [np.zeros(3)]
    for i, L in enumerate(lengths):
        if i:
            heading += turns[i - 1]
        d = np.array([np.cos(heading), np.sin(heading), climb[i]])
        p = p + L * d / np.linalg.norm(d)
        pts.append(p)
    return np.array(pts)


@settings(max_examples=60, deadline=None)
@given(polylines(), st.sampled_from([0.013, 0.05, 0.5, 2.0]))
def test_line_arc_path_stays_within_deviation_and_is_smooth(w, delta):
    path = LineArcPath(w, delta)
    s = np.linspace(0, path.length, 2000)
    q = path(s, 0)
    assert np.all(_point_polyline_distance(q, w) <= delta + 1e-9)
    assert np.allclose(np.linalg.norm(path(s, 1), axis=1), 1.0)
    # tangent continuous across joints, positions continuous, ends on the waypoints
    j = path.joints[1:-1]
    assert np.allclose(path(j - 1e-9, 1), path(j + 1e-9, 1), atol=1e-6)
    assert np.allclose(path(j - 1e-9, 0), path(j + 1e-9, 0), atol=1e-6)
    assert np.allclose(path(0.0), w[0]) and np.allclose(path(path.length), w[-1])
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1).sum()
    assert path.length <= seg + 1e-9
    # arc length parametrisation: a chord is never longer than its parameter step, and equal on lines
    chord = np.linalg.norm(np.diff(q, axis=0), axis=1)
    assert np.all(chord <= np.diff(s) * (1 + 1e-9))
    e0 = np.searchsorted(path.s0, s[:-1], side="right") - 1
    e1 = np.searchsorted(path.s0, s[1:], side="right") - 1
    on_line = (e0 == e1) & (path.kind[e0] == 0)
    assert np.allclose(chord[on_line], np.diff(s)[on_line], rtol=1e-6, atol=1e-9)


# -- the problem's checker --------------------------------------------------------------------
def test_checker_rejects_too_fast_and_unsafe_and_moving_ends():
    res = solve("stop", CORNERED)
    sol = res.solution
    assert CORNERED.violations(sol) == []
    faster = TimedPath(sol.t_s * 0.9, sol.q_mm, sol.v_mm_s / 0.9, sol.duration_s * 0.9)
    assert any("acceleration" in v for v in CORNERED.violations(faster))
    low = sol.q_mm.copy()
    mid = len(low) // 2
    low[mid, 2] = 5.5
    assert any("safe height" in v for v in CORNERED.violations(TimedPath(sol.t_s, low, sol.v_mm_s, sol.duration_s)))
    v = sol.v_mm_s.copy()
    v[-1, 0] = 5.0
    assert any("rest" in x for x in CORNERED.violations(TimedPath(sol.t_s, sol.q_mm, v, sol.duration_s)))
    assert CORNERED.violations("nope")
    with pytest.raises(InvalidProblem):
        TransitionProblem([[0, 0, 1], [50, 50, 1], [100, 0, 1]], VMAX, AMAX, z_safe_mm=5.0)
    with pytest.raises(InvalidProblem):
        TransitionProblem([[0, 0, 1], [1, 1, 1]], VMAX[:3], AMAX)


# -- solvers ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", solvers_for("transition"))
def test_conformance(name):
    if not is_available("transition", name):
        pytest.skip(f"backend of {name} not installed")
    res = check_conformance("transition", name, STRAIGHT, time_limit_s=10, slack_s=5)
    assert res.objective == pytest.approx(float(rest_to_rest_time(np.hypot(80, 40), 300 / (2 / np.sqrt(5)),
                                                                  3000 / (2 / np.sqrt(5)))), rel=1e-6)


@pytest.mark.parametrize("name", solvers_for("transition"))
def test_conformance_cornered(name):
    if not is_available("transition", name):
        pytest.skip(f"backend of {name} not installed")
    if not solver_class("transition", name).promises_solution(CORNERED):
        # a solver defined on part of the space declares it, and is never feasible outside it
        assert solver_class("transition", name).promises_solution(STRAIGHT)
        assert not solve(name, CORNERED).status.has_solution
        return
    check_conformance("transition", name, CORNERED, time_limit_s=10, slack_s=5)


def test_closed_form_is_not_a_feasible_transition_with_corners():
    res = solve("closed_form", CORNERED)
    assert res.status == Status.NO_SOLUTION
    assert any("acceleration" in v for v in res.extra["violations"])
    assert res.extra["claimed_duration_s"] < solve("stop", CORNERED).objective
    moving = solve("closed_form", STRAIGHT, v_motion_mm_s=20.0)
    assert moving.status == Status.NO_SOLUTION
    assert any("rest" in v for v in moving.extra["violations"])


def test_stop_equals_toppra_per_segment():
    rng = np.random.default_rng(0)
    for _ in range(8):
        p = random_transition(rng, deviation_mm=0.0)
        a, b = solve("stop", p), solve("toppra", p)
        assert a.status == b.status == Status.OPTIMAL
        assert abs(a.objective - b.objective) <= 1e-6 * a.objective


@pytest.mark.parametrize("delta", [0.05, 0.5, 2.0])
def test_toppra_and_socp_agree_and_stay_safe(delta):
    rng = np.random.default_rng(int(delta * 100))
    for _ in range(3):
        p = random_transition(rng, deviation_mm=delta)
        tp, sc, stop = solve("toppra", p), solve("socp", p), solve("stop", p)
        assert tp.status.has_solution and sc.status.has_solution, (tp.extra, sc.extra)
        assert abs(tp.objective - sc.objective) <= 0.005 * sc.objective
        for r in (tp, sc):
            q = r.solution.q_mm[:, :3]
            assert np.max(_point_polyline_distance(q, p.waypoints)) <= delta + 1e-6
            far = np.min([np.linalg.norm(q[:, :2] - p.waypoints[i, :2], axis=1) for i in (0, -1)], axis=0)
            assert np.all(q[far > p.lift_radius_mm, 2] >= p.z_safe_mm - 1e-6)
            assert np.all(q[:, 2] >= p.waypoints[0, 2] - 1e-6)
        assert tp.objective < stop.objective    # rounded corners need no stop


def test_toppra_rejects_unknown_backend_option():
    with pytest.raises(InvalidOptions, match=r"unknown backend option\(s\) \['h0'\]"):
        get_solver("transition", "toppra").solve(CORNERED, SolveOptions(backend={"h0": 1}))


def test_machine_adapter_matches_solver():
    from hybridfab.additive.transitions import stop_times, transition_problem
    from hybridfab.machine import load_machine

    m = load_machine("desktop")
    p = transition_problem(m, [10, 10, 5], [200, 150, 5], 25.0, deviation_mm=0.5)
    stop = solve("stop", p)
    assert stop.status.has_solution
    assert stop_times(m, [[10, 10, 5]], [[200, 150, 5]], 25.0)[0] == pytest.approx(stop.objective, rel=1e-12)
    tp = solve("toppra", p)
    assert tp.status.has_solution and tp.objective <= stop.objective * (1 + 1e-6)
    # desktop: 150 mm/s travel, 1500 mm/s^2, Z 12 mm/s
    assert np.max(tp.solution.speed_mm_s) <= 150 * (1 + p.limit_rtol)
