"""The compiled path writer writes, to the byte, what the Python writer writes.

``GCodeEmitter._segments`` writes a path's G1 lines with the numba kernel of
:mod:`hybridfab.gcode._write_kernel`; ``_segments_py`` is the Python reference. Checked: the
kernel's numbers against :func:`fmt` (hypothesis doubles, exact ties, the near-ties around
them), random paths and emitter states, and whole plans (every strategy and flavour) and an
imported PrusaSlicer plate written both ways.
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridfab.additive.plan import move_settings, plan_plate
from hybridfab.additive.transitions import MoveTimer
from hybridfab.gcode import _write_kernel as K
from hybridfab.gcode.plan_writer import slicer_states, write_schedule
from hybridfab.gcode.writer import GCodeEmitter, fmt, write_plate
from hybridfab.machine import load_machine
from hybridfab.toolpath import Path as ToolPath
from hybridfab.toolpath.features import Feature
from tests.test_plan_sequence import FAST, SLICE, low_gantry, make_plate

DATA = Path(__file__).parent / "data" / "gcode"


def kernel_fmt(values, d: int) -> list[str] | None:
    out = np.empty(24 * len(values) + 1, np.uint8)
    m = K.format_fixed(np.asarray(values, dtype=float), d, out)
    return None if m < 0 else out[:m].tobytes().decode("ascii").split("\n")[:-1]


def near(v: float, k: int = 3) -> list[float]:
    """``v`` and its ``k`` neighbouring doubles on each side."""
    out, lo, hi = [v], v, v
    for _ in range(k):
        lo, hi = np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)
        out += [float(lo), float(hi)]
    return out


def test_exact_ties_round_half_to_even_and_their_neighbours_do_not():
    vals = []
    for d in (3, 4, 5):
        for r in (0, 1, 2, 3, 12, 125, 1234567, -1, -2, -3, -12, -99999):
            x = (Fraction(r) + Fraction(1, 2)) / 10 ** d     # halfway between two written values
            vals += near(float(x))
        vals += [0.0625, 0.1875, -0.0625, 2.5e-4, 1.5e-5, -1.5e-5, 0.0005, 0.00015]
    vals += [0.0, -0.0, 1e-31, -1e-31, 1e-12, -1e-12, 999999999.9999, -999999999.99999, 123.0, 7e-4]
    for d in (3, 4, 5):
        assert kernel_fmt(vals, d) == [fmt(v, d) for v in vals]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.floats(-1e9, 1e9, exclude_min=True, exclude_max=True),
                          st.floats(-10, 10), st.integers(-10 ** 8, 10 ** 8).map(lambda i: i / 2 ** 11),
                          st.integers(-10 ** 9, 10 ** 9).map(lambda i: (i + 0.5) / 1000)), min_size=1, max_size=40),
       st.sampled_from([3, 4, 5]))
def test_kernel_numbers_are_fmt(values, d):
    values = [v for x in values for v in near(x, 1) if abs(v) < 1e9]     # the kernel's range
    assert kernel_fmt(values, d) == [fmt(v, d) for v in values]


def test_what_the_kernel_cannot_write_it_refuses():
    for v in (np.nan, np.inf, -np.inf, 1e9, -2e12):
        assert kernel_fmt([1.0, v], 3) is None


def _pair(relative_e: bool, pos, feed, width):
    machine = load_machine("desktop")
    out = []
    for _ in range(2):
        em = GCodeEmitter(machine, relative_e=relative_e)
        em.pos[:] = pos
        em.feed_mm_s, em._width, em.e = feed, width, 3.25
        out.append(em)
    return out


COORD = st.one_of(st.sampled_from([0.0, 0.0004, 0.0005, 0.0006, 1.2345678, -3.0625, 0.00049999999999]),
                  st.floats(-300, 300))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(COORD, COORD, COORD, st.sampled_from([0.0, 0.0, 0.05, -0.8, 1e-6, 0.123456, np.nan]),
                          st.sampled_from([30.0, 30.0 + 1e-12, 30.0 + 1e-8, 30.0 - 3e-9, 45.5, 2.5e-4, np.nan]),
                          st.sampled_from([0.0, 0.45, 0.45 + 1e-7, 0.45 + 2e-6, 0.45 - 9e-7, 0.6, 0.00005])),
                min_size=1, max_size=12),
       st.booleans(), st.booleans(), st.sampled_from([(10.0, 10.0, 0.2), (np.nan, np.nan, np.nan), (np.nan, 5.0, 0.2)]),
       st.sampled_from([None, 30.0]), st.sampled_from([None, 0.45]), st.booleans())
def test_random_paths_write_as_the_python_writer(segs, relative_e, travel, pos, feed, width, odd):
    xyz = np.cumsum([[0.0, 0.0, 0.0]] + [s[:3] for s in segs], axis=0) + np.nan_to_num(pos)
    if odd:                       # a value the kernel refuses: the Python writer writes the path
        xyz[-1, 0] = 2e9
    e, f, w = (np.array([s[k] for s in segs]) for k in (3, 4, 5))
    if not any(np.isnan(e)):
        e = np.where(np.isnan(e), 0.0, e)
    path = ToolPath(xyz, np.nan_to_num(e), f, Feature.TRAVEL if travel else Feature.PERIMETER, w, 0.2)
    fast, ref = _pair(relative_e, pos, feed, width)
    fast._segments(path)
    ref._segments_py(path)
    assert fast.text() == ref.text()
    assert fast.pos.tobytes() == ref.pos.tobytes()
    state = [repr((em.e, em.feed_mm_s, em._width, em.retracted_mm)) for em in (fast, ref)]
    assert state[0] == state[1]


@pytest.fixture(scope="module")
def plans():
    out = {}
    shapes = [("box", 6.0, 2.2, 40, 40), ("cyl", 5.0, 1.0, 85, 40), ("box", 4.0, 3.0, 40, 85),
              ("cyl", 7.0, 1.4, 130, 85)]
    for strategy, clearance in (("band", 2.0), ("sequential", 5.0), ("layer", 2.0)):
        machine = low_gantry(clearance)
        plate, names, fps, heights = make_plate(shapes, machine)
        plan = dataclasses.replace(FAST, verify=False)
        ms = move_settings(plan, SLICE)
        res = plan_plate(plate, machine, fps, names, heights, plan, ms, requested=strategy)
        out[strategy] = (plate, res.schedule, machine, MoveTimer(machine, ms))
    return out


def _both(monkeypatch, write, *args, **kw) -> tuple[str, str]:
    """The text written with the kernel (which must write every path itself) and with the
    Python writer."""
    fallbacks = []
    with monkeypatch.context() as m:
        m.setattr(GCodeEmitter, "_segments_py", lambda em, path: fallbacks.append(path))
        fast = write(*args, **kw)
    assert not fallbacks
    with monkeypatch.context() as m:
        m.setattr(GCodeEmitter, "_segments", GCodeEmitter._segments_py)
        ref = write(*args, **kw)
    return fast, ref


@pytest.mark.parametrize("flavor", ["marlin", "klipper", "reprap"])
@pytest.mark.parametrize("strategy", ["band", "sequential", "layer"])
def test_plans_are_written_byte_for_byte_as_before(plans, monkeypatch, strategy, flavor):
    plate, schedule, machine, timer = plans[strategy]
    fast, ref = _both(monkeypatch, write_schedule, plate, schedule, machine, timer, flavor=flavor,
                      header=["a header line"])
    assert fast == ref
    assert fast.count("\nG1 ") > 1000


def test_an_imported_prusaslicer_plate_is_written_as_before(monkeypatch):
    from hybridfab.additive.gcode_import import import_gcode

    machine = load_machine("desktop")
    plate = import_gcode(DATA / "prusa_two_objects.gcode")
    fast, ref = _both(monkeypatch, write_plate, plate, machine)
    assert fast == ref and fast.count("\nG1 ") > 1000
    seq = plate.one_by_one()
    fast, ref = _both(monkeypatch, write_plate, plate, machine, sequence=seq)
    assert fast == ref
    assert slicer_states(plate) is not None
