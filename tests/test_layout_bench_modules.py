"""The pack and orient stage modules of the benchmark harness."""

from pathlib import Path

import pytest

from formulations.orient import OrientProblem
from formulations.pack import PackProblem
from hybridfab.benchmarks import stage_modules
from hybridfab.errors import UserError


def test_stage_modules_registered_and_load():
    mods = stage_modules()
    assert {"pack", "orient"} <= set(mods)
    (inst,) = mods["pack"].load_instances(["random:6:2"])
    assert isinstance(inst.problem, PackProblem) and inst.size == 6
    assert inst.problem.bed_mm == (250.0, 210.0) and inst.problem.margin_mm == 3.0
    with pytest.raises(UserError, match="random:N"):
        mods["pack"].load_instances(["bogus"])
    paths = mods["orient"].default_instances()
    assert any(Path(p).name == "tower101.stl" for p in paths)
    (o,) = mods["orient"].load_instances([paths[0]])
    assert isinstance(o.problem, OrientProblem)
