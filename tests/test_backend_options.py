"""A misspelt backend option is the caller's error for every pack and orient solver: one
InvalidOptions naming the solver, never silently ignored and never a crash Result."""

import numpy as np
import pytest
import trimesh

from formulations.orient import OrientProblem
from formulations.pack import PackProblem
from solvers import InvalidOptions, SolveOptions, get_solver, solvers_for

PACK = PackProblem(np.array([[30, 20], [20, 20]], float), bed_mm=(250, 210), margin_mm=3, cost="chebyshev")
BOX = trimesh.creation.box((20, 20, 10))
ORIENT = OrientProblem(BOX.vertices, BOX.faces)
CASES = [("pack", n, PACK) for n in solvers_for("pack")] + [("orient", n, ORIENT) for n in solvers_for("orient")]


@pytest.mark.parametrize("stage,name,problem", CASES, ids=[f"{s}-{n}" for s, n, _ in CASES])
def test_misspelt_backend_option_is_refused(stage, name, problem):
    with pytest.raises(InvalidOptions, match=f"{stage}/{name}.*no_such_option_xyz"):
        get_solver(stage, name).solve(problem, SolveOptions(time_limit_s=2, backend={"no_such_option_xyz": 1}))
