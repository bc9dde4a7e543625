"""Cancel-object labels: every part's block is self-contained, so cancelling any parts leaves a
valid file (E, Z, temperatures) for the rest; Klipper's EXCLUDE_OBJECT_DEFINE carries names,
centres and polygons."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from hybridfab.additive.plan import move_settings, plan_plate
from hybridfab.errors import UserError
from hybridfab.gcode.exclude import check_exclusions, exclude_objects, object_labels
from hybridfab.gcode.moves import Kind
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.verify import PartFootprint
from hybridfab.gcode.writer import klipper_names
from tests.test_plan_sequence import FAST, SLICE, low_gantry, make_plate, plates

SHAPES = [("box", 6.0, 2.2, 40, 40), ("cyl", 5.0, 1.0, 85, 40), ("box", 4.0, 3.0, 40, 85),
          ("cyl", 7.0, 1.4, 130, 85)]


def footprints(names, fps):
    return [PartFootprint(n, np.asarray(f.exterior.coords)[:-1]) for n, f in zip(names, fps)]


@pytest.fixture(scope="module")
def plans():
    out = {}
    # a 2 mm gantry: 1 mm bands (three for the tallest part); 5 mm: room for sequential
    for strategy, flavor, clearance in (("band", "marlin", 2.0), ("sequential", "klipper", 5.0),
                                        ("layer", "reprap", 2.0)):
        machine = low_gantry(clearance)
        plate, names, fps, heights = make_plate(SHAPES, machine)
        plan = dataclasses.replace(FAST, flavor=flavor)
        res = plan_plate(plate, machine, fps, names, heights, plan, move_settings(plan, SLICE), requested=strategy)
        assert res.verdict.ok, res.verdict.summary()
        out[strategy] = (res.gcode, machine, footprints(names, fps))
    return out


@pytest.mark.parametrize("strategy", ["band", "sequential", "layer"])
def test_cancelling_any_one_or_two_parts_leaves_a_valid_file(plans, strategy):
    text, machine, parts = plans[strategy]
    checks = check_exclusions(text, machine, parts, max_parts=2)
    assert len(checks) == 4 + 6
    bad = [(c.cancelled, c.verdict.summary(), [str(v) for v in c.verdict.violations[:3]])
           for c in checks if not c.ok]
    assert not bad


def test_cancelled_parts_print_nothing_and_the_rest_prints_the_same(plans):
    text, _, _ = plans["band"]
    labels = object_labels(text)
    full = parse_gcode(text)

    def printed(parsed):
        m = parsed.moves
        names = [o.name for o in parsed.objects]
        pr = (m.kind == Kind.PRINT) & (m.part >= 0)
        return {names[k]: float(m.de[pr & (m.part == k)].sum()) for k in np.unique(m.part[pr])}

    before = printed(full)
    rest = parse_gcode(exclude_objects(text, labels[:2]))
    after = printed(rest)
    assert set(after) == set(labels[2:])
    for name in labels[2:]:
        assert after[name] == pytest.approx(before[name], abs=1e-4)
    # temperatures and fan commands are never dropped with a part
    keep = re.compile(r"^(M104|M109|M140|M190|M106|M107)\b")
    assert [ln for ln in text.splitlines() if keep.match(ln)] == \
           [ln for ln in exclude_objects(text, labels[:2]).splitlines() if keep.match(ln)]


def test_the_travel_into_a_block_and_its_retract_lie_inside_the_labels(plans):
    """From the first part's label to the last one's end, nothing moves outside a label: the
    retract and lift end a block, the travel, lowering and de-retract start the next."""
    for strategy in ("band", "sequential", "layer"):
        text, _, _ = plans[strategy]
        lines = text.splitlines()
        first = next(i for i, ln in enumerate(lines) if ln.startswith("; printing object"))
        last = max(i for i, ln in enumerate(lines) if ln.startswith("; stop printing object"))
        depth, outside, entries = 0, [], 0
        for ln in lines[first:last + 1]:
            if ln.startswith("; printing object"):
                depth += 1
                entries += 1
            elif ln.startswith("; stop printing object"):
                depth -= 1
            elif depth == 0 and ln.startswith(("G0", "G1", "G2", "G3")):
                outside.append(ln)
        assert depth == 0 and entries >= len(SHAPES)
        assert not outside, (strategy, outside[:5])


def test_a_broken_label_is_caught_by_the_check(plans):
    """Moving the de-retract of one block outside its label makes a cancelled neighbour break
    the rest: the check must see it (it can fail)."""
    text, machine, parts = plans["band"]
    lines = text.splitlines()
    starts = [i for i, ln in enumerate(lines) if ln.startswith("; printing object")]
    i = starts[3]                      # a block that follows another part's block
    # put the previous block's end label before its retract and lift
    j = max(k for k in range(i) if lines[k].startswith("; stop printing object"))
    m486 = j - 1 if lines[j - 1].startswith("M486 S-1") else j
    lift = next(k for k in range(m486 - 1, 0, -1) if lines[k].startswith("G1") and " E" in lines[k])
    broken = lines[:lift] + lines[m486:j + 1] + lines[lift:m486] + lines[j + 1:]
    checks = check_exclusions("\n".join(broken) + "\n", machine, parts, max_parts=1)
    assert any(not c.ok for c in checks)


def test_klipper_defines_name_centre_and_polygon(plans):
    text, _, parts = plans["sequential"]
    defs = [ln for ln in text.splitlines() if ln.startswith("EXCLUDE_OBJECT_DEFINE")]
    assert len(defs) == len(SHAPES)
    names = []
    for d in defs:
        m = re.fullmatch(r"EXCLUDE_OBJECT_DEFINE NAME=(\w+) CENTER=(-?[\d.]+),(-?[\d.]+) POLYGON=(\S+)", d)
        assert m, d
        names.append(m.group(1))
        poly = np.array(json.loads(m.group(4)))
        assert poly.ndim == 2 and poly.shape[1] == 2 and len(poly) >= 3
        assert " " not in m.group(4)
        cx, cy = float(m.group(2)), float(m.group(3))
        assert poly[:, 0].min() <= cx <= poly[:, 0].max() and poly[:, 1].min() <= cy <= poly[:, 1].max()
    assert len(set(names)) == len(names)
    for n in names:
        assert f"EXCLUDE_OBJECT_START NAME={n}" in text and f"EXCLUDE_OBJECT_END NAME={n}" in text


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.text(alphabet="ab _.-#A", min_size=0, max_size=4), min_size=1, max_size=8))
def test_klipper_names_are_unique_and_stable(labels):
    names = klipper_names(labels)
    assert len({n.upper() for n in names}) == len(names)
    assert all(re.fullmatch(r"\w+", n) for n in names)
    assert klipper_names(labels) == names
    # a name depends only on the labels before it
    assert klipper_names(labels[:-1]) == names[:-1]


def test_unknown_label_is_an_error(plans):
    text, _, _ = plans["band"]
    with pytest.raises(ValueError, match="no object labelled"):
        exclude_objects(text, ["nosuch"])


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plates(), st.sampled_from(["marlin", "klipper", "reprap"]), st.sampled_from(["band", "sequential"]))
def test_random_plates_stay_valid_with_any_two_parts_cancelled(shapes, flavor, strategy):
    machine = low_gantry(5.0 if strategy == "sequential" else 2.0)
    plate, names, fps, heights = make_plate(shapes, machine)
    plan = dataclasses.replace(FAST, flavor=flavor)
    try:
        res = plan_plate(plate, machine, fps, names, heights, plan, move_settings(plan, SLICE), requested=strategy)
    except UserError:
        assume(False)               # the strategy is impossible on this plate (it says why)
    assert res.verdict.ok
    bad = [(c.cancelled, c.verdict.summary()) for c in check_exclusions(res.gcode, machine, footprints(names, fps))
           if not c.ok]
    assert not bad
