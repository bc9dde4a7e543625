"""The driver: a job's [solvers] table picks each stage's solvers, every call lands in one run log,
a custom cost from the job file reaches the solver, and a bad entry is one line with a hint."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from formulations.pack import PackProblem
from hybridfab.config.job import load_job
from hybridfab.driver import DEFAULT_CHAINS, Driver, StagePlan
from hybridfab.errors import UserError

BASE = """machine = "desktop"
[[parts]]
mesh = "box.stl"
orient = "keep"
copies = 2
[[parts]]
mesh = "cyl.stl"
orient = "keep"
[layout]
time_limit_s = 2
[slicing]
perimeters = 1
top_layers = 1
bottom_layers = 1
[plan]
band_divisors = [1]
estimate = false
"""

COST_MODULE = '''
import numpy as np

CALLS = []

def corner(problem, centres):
    """Sum of the centres' coordinates: pulls every part towards the bed's (0, 0) corner."""
    CALLS.append(len(centres))
    return float(np.sum(centres))
'''


@pytest.fixture(scope="module")
def jobdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("driver")
    trimesh.creation.box((8, 8, 1.2)).apply_translation((0, 0, 0.6)).export(d / "box.stl")
    trimesh.creation.cylinder(radius=4, height=1.0, sections=24).apply_translation((0, 0, 0.5)).export(d / "cyl.stl")
    (d / "mycost_driver.py").write_text(COST_MODULE)
    return d


def _job(jobdir, extra: str, name: str = "job.toml"):
    p = jobdir / name
    p.write_text(BASE + extra)
    return load_job(p)


# -- the [solvers] table -----------------------------------------------------------------------
def test_solvers_table_forms(jobdir):
    job = _job(jobdir, '[solvers]\ntsp = ["circuit", "two_opt"]\ntransition = "toppra"\n'
                       'pack = { chain = ["cpsat", "ga"], time_limit_s = 3, seed = 2, '
                       'backend = { ga = { population = 12 } } }\n')
    d = Driver.for_job(job)
    assert d.chain("tsp") == ("circuit", "two_opt") and d.chain("transition") == ("toppra",)
    p = d.plan("pack")
    assert p.chain == ("cpsat", "ga") and p.time_limit_s == 3 and p.seed == 2
    assert p.options("ga").backend == {"population": 12} and p.options("cpsat").backend == {}
    # what the job does not name: the declared defaults and the sections' settings
    assert d.chain("orient") == DEFAULT_CHAINS["orient"]
    assert Driver.for_job(_job(jobdir, "")).chain("pack") == DEFAULT_CHAINS["pack"]


def test_solvers_table_wins_over_the_section_key(jobdir):
    job = _job(jobdir, '[solvers]\npack = "ga"\n').replace(
        layout=dataclasses.replace(load_job(jobdir / "job.toml").layout, solver=("cpsat",)))
    assert Driver.for_job(job).chain("pack") == ("ga",)
    only_section = _job(jobdir, "").replace(layout=dataclasses.replace(_job(jobdir, "").layout, solver="decomp"))
    assert Driver.for_job(only_section).chain("pack") == ("decomp",)


@pytest.mark.parametrize("extra, message", [
    ('[solvers]\ntspp = "circuit"\n', "unknown key 'tspp' in [solvers]; did you mean 'tsp'?"),
    ('[solvers]\ntsp = "circut"\n', "did you mean 'circuit'?"),
    ('[solvers]\npack = { chian = ["ga"] }\n', "unknown key 'chian' in solvers.pack; did you mean 'chain'?"),
    ('[solvers]\npack = { time_limit_s = 3 }\n', "a table needs chain = [...]"),
    ('[solvers]\npack = { chain = ["ga"], time_limit_s = -1 }\n', "must be a positive number of seconds"),
    ('[solvers]\npack = { chain = ["ga"], backend = { ga = { populaton = 3 } } }\n',
     "pack/ga: unknown backend option(s) ['populaton']"),
    ('[solvers]\npack = { chain = ["ga"], backend = { cpsat = {} } }\n', "'cpsat' is not in the pack chain"),
    ('[solvers]\ntsp = 3\n', "must be a solver name, a list of names or a table"),
    ('[solvers]\ncost.pack = "mycost_driver"\n', 'must be "module:function"'),
    ('[solvers]\ncost.pack = "no_such_module_xyz:f"\n', "no module 'no_such_module_xyz'"),
    ('[solvers]\ncost.pack = "mycost_driver:cornr"\n', "did you mean 'corner'?"),
    ('[solvers]\ncost.tsp = "mycost_driver:corner"\n', "custom cost to orient, pack only"),
])
def test_bad_solvers_entries_are_one_line_errors(jobdir, extra, message):
    with pytest.raises(UserError) as exc:
        _job(jobdir, extra, name="bad.toml")
    text = str(exc.value)
    assert message in text and "\n" not in text


def test_bad_solvers_entry_on_the_command_line_exits_2_without_traceback(jobdir, tmp_path):
    (jobdir / "cli_bad.toml").write_text(BASE + '[solvers]\ntransition = "toppr"\n')
    r = subprocess.run([sys.executable, "-m", "hybridfab", "plan", jobdir / "cli_bad.toml", "--out", tmp_path / "o",
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "did you mean 'toppra'?" in lines[0] and "Traceback" not in r.stderr


# -- the run log and the choice it records -------------------------------------------------------
def test_job_solvers_table_changes_the_chosen_solver_in_plan_json(jobdir, tmp_path):
    from hybridfab.additive.plan import run_plan
    from hybridfab.report.plan_report import write_report

    assert Driver.for_job(_job(jobdir, "")).chain("tsp") == ("circuit",)      # what runs by default
    job = _job(jobdir, '[solvers]\ntsp = "two_opt"\npack = { chain = ["ga"], time_limit_s = 0.5 }\n',
               name="named.toml")
    # bands: their orders go through the tsp stage (one by one has no band of two parts)
    data = run_plan(job.replace(plan=dataclasses.replace(job.plan, verify=False, strategy="band")), tmp_path / "b",
                    quiet=True, report=write_report)
    calls = data["run_log"]["calls"]
    assert [c["solver"] for c in calls if c["key"] == "pack"] == ["ga"]
    band = [c for c in calls if c["key"] == "tsp" and "evaluator" not in c]
    assert band and {c["solver"] for c in band} == {"two_opt"}
    assert data["run_log"]["plans"]["tsp"]["chain"] == ["two_opt"]
    # plan.json keeps its Result list; every solver that ran is in it
    assert {(r["stage"], r["solver"]) for r in data["results"]} >= {("pack", "ga"), ("tsp", "two_opt")}
    on_disk = json.loads((tmp_path / "b" / "plan.json").read_text())
    assert on_disk["run_log"]["plans"]["pack"]["source"] == "[solvers]"
    report = (tmp_path / "b" / "report.html").read_text()
    assert "band order" in report and "two_opt" in report and "evaluator stop_time_batch" in report


def test_custom_pack_cost_from_the_job_file_reaches_the_heuristic(jobdir):
    from hybridfab.additive.layout import plan_layout

    plain = plan_layout(_job(jobdir, '[solvers]\npack = { chain = ["ga"], time_limit_s = 1.5 }\n', name="p.toml"))
    job = _job(jobdir, '[solvers]\npack = { chain = ["ga"], time_limit_s = 1.5 }\n'
                       'cost.pack = "mycost_driver:corner"\n', name="c.toml")
    custom = plan_layout(job)
    import mycost_driver

    assert mycost_driver.CALLS, "the job's cost function was never called"
    r = custom.pack_result
    assert r.solver == "ga" and r.status.has_solution
    assert r.objective == pytest.approx(float(np.sum(r.solution)))       # the custom cost, recomputed
    # the corner cost pulls the parts to (0, 0): far below where the tour cost leaves them
    assert float(np.sum(r.solution)) < float(np.sum(plain.pack_result.solution)) - 20
    assert custom.driver.plan("pack").cost_name == "mycost_driver:corner"


def test_custom_cost_skips_an_exact_solver_that_cannot_encode_it(jobdir):
    from hybridfab.additive.layout import plan_layout

    job = _job(jobdir, '[solvers]\npack = { chain = ["cpsat", "ga"], time_limit_s = 1 }\n'
                       'cost.pack = "mycost_driver:corner"\n', name="k.toml")
    lay = plan_layout(job)
    call = [c for c in lay.driver.log.calls if c.key == "pack"][0]
    assert call.chosen.solver == "ga"
    assert call.skipped and call.skipped[0].startswith("cpsat: pack/cpsat cannot minimise a 'callable' cost")


def test_single_part_goes_through_the_registered_centre_solver():
    from solvers import get_solver

    p = PackProblem(np.array([[20.0, 10.0]]), bed_mm=(200, 100), cost="chebyshev")
    d = Driver()
    r = d.solve("place", p)
    assert r.solver == "centre" and r.status.value == "optimal"
    assert np.allclose(r.solution, [[100, 50]])
    # a custom cost: centre refuses it before any work and the chain's ga takes it
    q = PackProblem(np.array([[20.0, 10.0]]), bed_mm=(200, 100), cost=lambda prob, xy: float(np.sum(xy)))
    r2 = Driver({"place": StagePlan("place", DEFAULT_CHAINS["place"], 1.0)}).solve("place", q)
    assert r2.solver == "ga" and r2.objective < 100
    with pytest.raises(Exception, match="single rectangle"):
        get_solver("pack", "centre").solve(PackProblem(np.ones((2, 2)), bed_mm=(50, 50)))


def test_a_named_transition_solver_times_and_shapes_the_moves():
    """toppra named in the plan changes the plan's move times and the written moves; the default
    keeps the fast evaluator (and records that it did)."""
    from hybridfab.additive.plan import move_settings, plan_plate
    from tests.test_plan_sequence import FAST, SLICE, low_gantry, make_plate

    machine = low_gantry(2.0)
    plate, names, fps, heights = make_plate([("box", 8.0, 2.2, 50, 50), ("cyl", 8.0, 2.2, 120, 80)], machine)
    out = {}
    for ts in ("stop", "toppra"):
        d = Driver({"transition": StagePlan("transition", (ts,), 2.0)})
        out[ts] = plan_plate(plate, machine, fps, names, heights, FAST, move_settings(FAST, SLICE),
                             requested="band", driver=d)
    stop, top = out["stop"], out["toppra"]
    assert top.schedule.transition_s < stop.schedule.transition_s
    assert top.gcode != stop.gcode
    assert top.verdict.ok and stop.verdict.ok, [str(v) for v in top.verdict.violations[:3]]
    calls = {ts: [c.to_dict() for c in o.driver.log.calls if c.key == "transition"] for ts, o in out.items()}
    assert calls["stop"][0]["evaluator"] == "stop_time_batch"
    t = calls["toppra"][0]
    assert t["solver"] == "toppra" and t["solved"] == t["moves"] == int(top.schedule.inter.sum())
    assert t["total_s"] == pytest.approx(top.schedule.transition_s)


# -- carving's order: a registered baseline, no swallowed names ---------------------------------
def _logo():
    from hybridfab.subtractive.image import Paths2D

    rng = np.random.default_rng(5)
    lines = [np.array([p, p + rng.uniform(-5, 5, 2)]) for p in rng.uniform(0, 60, (12, 2))]
    return Paths2D(lines, [False] * len(lines), "svg", 1.0)


def test_carving_order_goes_through_the_stage_and_names_are_checked():
    from hybridfab.subtractive.ordering import order_paths, order_problem
    from solvers import UnknownSolver, get_solver

    logo = _logo()
    nn = order_paths(logo, "nearest_neighbour")
    assert nn.solver == "nearest_neighbour" and nn.result["solver"] == "nearest_neighbour"
    best = order_paths(logo)                                  # the driver's default chain
    assert best.solver == DEFAULT_CHAINS["order"][0] and best.penup_mm <= nn.penup_mm + 1e-9
    with pytest.raises(UnknownSolver, match="nosuch"):
        order_paths(logo, "nosuch")
    # the registered baseline is the same walk on tours: valid, fixed ends respected
    from formulations.tsp import TourProblem

    p = TourProblem(points=np.random.default_rng(1).uniform(0, 50, (15, 2)), closed=False, start=3, end=7)
    r = get_solver("tsp", "nearest_neighbour").solve(p)
    assert r.status.has_solution and p.violations(r.solution) == [] and r.solution[0] == 3
    assert order_problem(logo).violations(nn_sol := get_solver("tsp", "nearest_neighbour").solve(
        order_problem(logo)).solution) == [] and len(nn_sol.order) == 12


def test_carve_job_solvers_table(tmp_path):
    from hybridfab.config.carve import CarveJob, carve_driver

    job = CarveJob(mesh="part.stl", image="logo.png", solvers={"order": "nearest_neighbour",
                                                                "flatten": {"chain": ["lscm"], "time_limit_s": 3}})
    d = carve_driver(job)
    assert d.chain("order") == ("nearest_neighbour",) and d.chain("flatten") == ("lscm",)
    assert d.plan("flatten").time_limit_s == 3
    legacy = carve_driver(CarveJob(mesh="part.stl", image="logo.png", order_solver="two_opt", flatten_solver="arap"))
    assert legacy.chain("order") == ("two_opt",) and legacy.chain("flatten") == ("arap",)
    with pytest.raises(UserError, match="unknown key 'pack' in \\[solvers\\]"):   # a print stage: not run here
        carve_driver(CarveJob(mesh="part.stl", image="logo.png", solvers={"pack": "ga"}))


def test_custom_pack_cost_also_places_a_single_part(jobdir):
    from hybridfab.additive.layout import plan_layout

    single = BASE.replace("copies = 2\n", "").split("[[parts]]\nmesh = \"cyl.stl\"")[0]
    p = jobdir / "one.toml"
    p.write_text(single + '[layout]\ntime_limit_s = 1\n[solvers]\ncost.pack = "mycost_driver:corner"\n')
    lay = plan_layout(load_job(p))
    call = [c for c in lay.driver.log.calls if c.stage == "pack"][0]
    assert call.key == "place" and call.chosen.solver == "ga"          # centre cannot encode it
    assert call.skipped[0].startswith("centre: pack/centre cannot minimise a 'callable' cost")
    assert lay.pack_result.objective == pytest.approx(float(np.sum(lay.pack_result.solution)))
