"""Every candidate schedule on fixed plates (no packing: the parts stand where the test puts
them) has the numbers the planner gave before its speed-ups (batched moves and band costs, the
incremental TSP search): labels, totals, moves, cooling groups and the chosen plan's order,
compared exactly with tests/data/plan/schedules_main.json, written once by that planner."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hybridfab.additive.plan import move_settings, plan_plate
from hybridfab.machine import load_machine
from tests.test_plan_sequence import FAST, SLICE, low_gantry, make_plate

FIXTURE = Path(__file__).parent / "data" / "plan" / "schedules_main.json"

PLATES = {
    "desktop": ("desktop", [("box", 8, 3, 30, 40), ("cyl", 6, 5, 60, 45), ("box", 5, 2, 40, 90),
                            ("cyl", 9, 4, 90, 100)]),
    "low gantry": ("low", [("box", 8, 3, 30, 40), ("cyl", 6, 5, 80, 45), ("box", 5, 2, 40, 110),
                           ("box", 12, 1.5, 150, 30), ("cyl", 4, 4.5, 200, 150)]),
    "many parts": ("hybrid-gantry", [("box" if k % 3 else "cyl", 6 + k % 4, 2 + (k % 5) * 0.5, 100 + 45 * (k % 6),
                                      100 + 170 * (k // 6)) for k in range(14)]),
}


def _jsonable(v):
    return json.loads(json.dumps(v, default=lambda x: x.tolist() if hasattr(x, "tolist") else str(x)))


@pytest.mark.parametrize("name", list(PLATES))
def test_candidates_and_choice_equal_the_stored_ones(name):
    ref = json.loads(FIXTURE.read_text())[name]
    mname, shapes = PLATES[name]
    machine = low_gantry(2.0) if mname == "low" else load_machine(mname)
    plate, names, fps, heights = make_plate(shapes, machine)
    out = plan_plate(plate, machine, fps, names, heights, FAST, move_settings(FAST, SLICE), requested="auto",
                     compare=True)
    got = {k: (v.summary() if hasattr(v, "summary") else v) for k, v in out.candidates.items()}
    assert list(got) == list(ref["candidates"])
    assert _jsonable(got) == ref["candidates"]
    assert out.schedule.label == ref["chosen"] and out.schedule.total_s == ref["total_s"]
    assert [list(map(int, s)) for s in out.schedule.sequence] == ref["sequence"]
    assert np.isfinite(out.schedule.total_s) and out.verdict.ok
