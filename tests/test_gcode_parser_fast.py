"""The compiled reader of plain G0/G1 lines gives exactly the reference reader's result.

``parse_gcode(text)`` reads the plain G0/G1 lines with a numba kernel and every other line
with the per-line Python reader; ``parse_gcode(text, fast=False)`` reads every line in Python.
Every column of the move table must match to the bit (NaN payloads and signed zeros included),
and so must every other field: warnings, objects, layers, arcs, commands, producer... The
files: PrusaSlicer's, our own plans in every strategy and flavour, a 5-axis carving program,
and hypothesis-made G-code mixing plain moves with everything the kernel must hand back.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridfab.additive.plan import move_settings, plan_plate
from hybridfab.gcode.moves import COLUMNS, ParsedGCode
from hybridfab.gcode.parser import _line_bytes, _Parser, parse_gcode, read_gcode_text
from tests.test_plan_sequence import FAST, SLICE, low_gantry, make_plate

DATA = Path(__file__).parent / "data" / "gcode"
FIELDS = ("lines", "warnings", "objects", "layers", "feature_labels", "arcs", "commands", "producer",
          "estimated_time_s", "config", "relative_e")


def differences(a: ParsedGCode, b: ParsedGCode) -> list[str]:
    """What differs between two parses: columns compared byte for byte, fields with ==."""
    out = []
    for c in COLUMNS:
        x, y = getattr(a.moves, c), getattr(b.moves, c)
        if x.dtype != y.dtype or x.shape != y.shape:
            out.append(f"{c}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}")
        elif x.dtype == object:
            if x.tolist() != y.tolist():
                out.append(c)
        elif np.ascontiguousarray(x).tobytes() != np.ascontiguousarray(y).tobytes():
            rows = np.flatnonzero((x.view(np.uint8) != y.view(np.uint8)).reshape(len(x), -1).any(axis=1))
            out.append(f"{c}: rows {rows[:5].tolist()}: {x[rows[:2]].tolist()} vs {y[rows[:2]].tolist()}")
    for f in FIELDS:
        if getattr(a, f) != getattr(b, f):
            out.append(f)
    for f in ("rotary_deg", "move_time_s"):
        x, y = getattr(a, f), getattr(b, f)
        if (x is None) != (y is None) or x is not None and x.tobytes() != y.tobytes():
            out.append(f)
    return out


def fast_rows(text: str) -> int:
    """How many rows the compiled reader made for ``text``."""
    lines = text.splitlines()
    p = _Parser(0.01, 1.0)
    p.run_fast(lines, *_line_bytes(lines))
    return p.n_fast


def assert_same(text, **kw) -> ParsedGCode:
    fast, ref = parse_gcode(text, **kw), parse_gcode(text, fast=False, **kw)
    assert not differences(fast, ref)
    return fast


@pytest.mark.parametrize("name", sorted(p.name for p in DATA.glob("*.gcode")))
def test_prusaslicer_files(name):
    text = read_gcode_text(DATA / name)
    parsed = assert_same(text)
    assert fast_rows(text) > 0.9 * len(parsed.moves)     # the kernel read the bulk of it


@pytest.fixture(scope="module")
def plans():
    out = {}
    shapes = [("box", 6.0, 2.2, 40, 40), ("cyl", 5.0, 1.0, 85, 40), ("box", 4.0, 3.0, 40, 85)]
    for strategy, flavor, clearance in (("band", "marlin", 2.0), ("sequential", "klipper", 5.0),
                                        ("layer", "reprap", 2.0)):
        machine = low_gantry(clearance)
        plate, names, fps, heights = make_plate(shapes, machine)
        plan = dataclasses.replace(FAST, flavor=flavor, verify=False)
        res = plan_plate(plate, machine, fps, names, heights, plan, move_settings(plan, SLICE), requested=strategy)
        out[strategy] = res.gcode
    return out


@pytest.mark.parametrize("strategy", ["band", "sequential", "layer"])
def test_our_plans(plans, strategy):
    text = plans[strategy]
    parsed = assert_same(text)
    assert fast_rows(text) > 0.95 * len(parsed.moves)
    # CRLF line ends and the lines given one by one (as a file object gives them)
    assert_same(text.replace("\n", "\r\n"))
    lines = text.splitlines(keepends=True)
    assert not differences(parse_gcode(lines), parse_gcode(lines, fast=False))


def test_a_five_axis_carving_program():
    from hybridfab.gcode.five_axis import GcodeSettings, write_gcode

    n = 12
    tips = np.c_[np.linspace(390, 410, n), np.full(n, 400.0), np.full(n, 20.0)]
    joints = np.c_[tips, np.zeros(n), np.linspace(0, 30, n)]
    text = write_gcode(joints, tips, ["clear", "approach", "plunge"] + ["carve"] * (n - 5) + ["retract", "clear"],
                       GcodeSettings(), ["test"])
    # plain 3-axis moves first: the kernel reads them, then hands the 5-axis part to Python
    text = "G21\nG90\nG1 X10 Y10 Z30 F3000\nG1 X20\n" + text
    parsed = assert_same(text)
    assert parsed.five_axis


def test_the_kernel_hands_back_every_line_it_does_not_know():
    text = "\n".join([
        "G90", "M82", "G92 E0", "G1 X1 Y2 Z0.3 E0.5 F1200", "G1X3Y4", "G1 X 5", "N12 G1 X6*40", "G1 X7 (note) Y8",
        "G1 X1e1", "G1 X1_0", "G1 X.", "G1 X-", "G1 X1.2.3", "G1 X", "G1 Xabc", "g01 x9 y10 e1.5", "G00 Z1",
        "G1 X123456789012345678.5", "G1 X1.00000000000000000000000001", "G1 X+.5 Y-.25 E+2.", "G1 F600",
        "G1 S5 X11", "G1 X12 X13", "G1\tX14\tE3", "  G1 X15   ; a comment", "G1.0 X16", "G10", "G1 X17 E2",
        "G91", "G1 X1 E1", "M83", "G90", "G1 X20 E0.5", "G20", "G1 X1 F10", "G21", "M220 S50", "M221 S110",
        "G1 X30 E1", "G2 X40 Y2 I5 J0 E1", "G1 X41 Y3", "G92 X0 Y0", "G1 X1 Y1 E1", "G1 E-1", "G1 E1",
        "G28", "G1 Z5", "G1 X-0 Y-0.000", "G1 X0.1 Y0.2 Z0.30000000000000004", "M999", "FOO BAR", "",
        "\t", "G1 A10 X1", "G1 X2 E1", "G93", "G1 X3 F60", "G94", "G1 X4",
    ]) + "\n"
    parsed = assert_same(text)
    assert parsed.five_axis and len(parsed.warnings) > 5


NUMBERS = st.one_of(
    st.floats(-1000, 1000).map(lambda v: f"{v:.3f}"),
    st.floats(-1000, 1000).map(lambda v: f"{v:.5f}"),
    st.floats(-1e6, 1e6).map(repr),
    st.integers(-10 ** 20, 10 ** 20).map(str),
    st.tuples(st.sampled_from(["", "-", "+"]), st.text("0123456789", max_size=20), st.sampled_from(["", "."]),
              st.text("0123456789", max_size=25)).map("".join),
    st.sampled_from(["-0", "0.", ".0", "1e3", "nan", "inf", "1_0", "", "-.", "0x1"]),
)
WORD = st.tuples(st.sampled_from("XYZEFxyzefSIJ"), NUMBERS).map("".join)
MOVE = st.tuples(st.sampled_from(["G1", "G0", "G01", "G00", "g1", "G10", "G1.0"]),
                 st.lists(WORD, max_size=6), st.sampled_from([" ", "\t", "  "]),
                 st.sampled_from(["", " ; c", ";c", "  "]), st.sampled_from(["", " ", "\t"])).map(
    lambda t: t[4] + t[0] + "".join(t[2] + w for w in t[1]) + t[3])
OTHER = st.sampled_from([
    "G90", "G91", "M82", "M83", "G92 E0", "G92 X1 Y2", "G92", "G20", "G21", "M220 S80", "M221 S90", "G10", "G11",
    "M207 S2", "G28", "G28 X", "G4 P100", ";TYPE:Perimeter", ";TYPE:Solid infill", ";WIDTH:0.45", ";HEIGHT:0.2",
    ";LAYER_CHANGE", ";Z:0.4", ";LAYER:3", "; printing object a id:0 copy 0", "; stop printing object a id:0 copy 0",
    'M486 S1 A"b"', "M486 S-1", "G2 X10 Y0 I5 J0 E1", "G3 X0 Y0 R5", "N10 G1 X1*33", "G1 X1 (c) Y2", "",
    "   ", "M104 S200", "EXCLUDE_OBJECT_START NAME=a", "EXCLUDE_OBJECT_END NAME=a", "M999", "G1 B5", "G93",
    "G94", "; TYPE:Skirt", ";WIDTH:x", "G17", "G18",
    # what str.splitlines, str.split or float() read differently from ASCII: Python's lines and words
    "G1 X1\x0c", "G1 X2 ; c\x1cG1 X3", "G1 X1\u00a0Y2", "G1 X1\x1f", "G1 X\u0663", "G1 X4\u2028G1 X5", "\x85G1 X6",
    "G1 X7\rG1 X8", "; caf\u00e9", "G1 X9 ; \u00e9",
])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(MOVE, MOVE, MOVE, OTHER), min_size=1, max_size=60),
       st.sampled_from(["\n", "\r\n", "\r", "\x0c"]), st.booleans())
def test_random_gcode_reads_the_same(lines, end, last):
    text = end.join(lines) + (end if last else "")
    assert_same(text)
    assert not differences(parse_gcode(lines), parse_gcode(lines, fast=False))     # lines as given


DECIMAL = st.tuples(st.sampled_from(["", "-", "+"]), st.text("0123456789", min_size=1, max_size=16),
                    st.text("0123456789", max_size=22)).map(lambda t: f"{t[0]}{t[1]}.{t[2]}")


@settings(max_examples=300, deadline=None)
@given(DECIMAL, DECIMAL)
def test_the_kernel_converts_numbers_as_python_float(x, e):
    """Decimals of up to 38 digits: the kernel reads those it can convert exactly (m / 10**k),
    to the bit of Python's float(); the others go to Python."""
    text = f"M83\nG1 X{x} E{e}\n"
    parsed = assert_same(text)
    if parsed.moves.end.size:
        # machine X = X word * unit + G92 offset (1.0, 0.0: -0.0 becomes 0.0)
        assert parsed.moves.end[-1, 0].tobytes() == np.float64(float(x) * 1.0 + 0.0).tobytes()
    digits = len((x + e).replace("-", "").replace("+", "").replace(".", "").lstrip("0"))
    if digits <= 15:
        assert fast_rows(text) == 1          # short decimals: the kernel's


def test_arcs_making_more_rows_than_lines_grow_the_kernels_buffers():
    text = "G1 X10 Y0 F600\n" + "G2 X10 Y0 I-10 J0 E1\nG1 X10.5 Y0 E0.1\n" * 20 + "G1 X0 Y0\n" * 5
    parsed = assert_same(text, arc_tolerance_mm=0.001)
    assert len(parsed.moves) > 4 * len(text.splitlines()) and fast_rows(text) == 26
