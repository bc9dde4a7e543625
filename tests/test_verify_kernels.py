"""The verifier's compiled checks give the numpy reference's answer exactly.

The collision check (``checks.check_collisions``, numba kernels) against the whole-array numpy
code of :mod:`tests.verify_reference`, and the overhang check's compiled support test against
its cKDTree / numpy version (``overhang._judge(fast=False)``), on small random plates: parts
printed layer by layer or one by one, travels diving through them, machines whose head boxes
do not contain the nozzle or span X low down, and G-code on a coarse grid (ties between
samples at equal distances). Violations, their lines and messages, the overhang report's
lengths and lines: equal, not merely close.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.gcode import _verify_kernels as kern
from hybridfab.gcode import overhang
from hybridfab.gcode.checks import check_collisions
from hybridfab.gcode.heightmap import _Grid, _samples
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.verify import PartFootprint, Verdict, Verifier
from hybridfab.machine import HeadBox, load_machine
from tests import verify_reference

DESKTOP = load_machine("desktop")
#: head boxes the shipped profiles do not have: one beside the nozzle (its window misses the
#: nozzle's cell), a low gantry spanning X, a small box at the tip
ODD = dataclasses.replace(DESKTOP, head=dataclasses.replace(DESKTOP.head, boxes=(
    HeadBox(name="side", z_min_mm=0.5, x_min_mm=3.0, x_max_mm=9.0, y_min_mm=-2.0, y_max_mm=4.0),
    HeadBox(name="gantry", z_min_mm=0.3, y_min_mm=-25.0, y_max_mm=-1.0, spans_x=True),
    HeadBox(name="skirt", z_min_mm=0.0, x_min_mm=-1.0, x_max_mm=1.0, y_min_mm=-1.0, y_max_mm=1.0))))

BARE = dataclasses.replace(DESKTOP, head=dataclasses.replace(DESKTOP.head, boxes=()))     # the nozzle alone


def _plate(seed: int, grid_mm: float | None = None) -> tuple[str, list[PartFootprint]]:
    """Random parts (rectangles printed as outlines plus a few infill lines) and travels, some
    of them low through the parts already printed."""
    rng = np.random.default_rng(seed)

    def q(v):
        v = np.asarray(v, float)
        return np.round(v / grid_mm) * grid_mm if grid_mm else np.round(v, 3)

    parts = []
    for _ in range(int(rng.integers(1, 4))):
        x0, y0 = q(rng.uniform(20, 150, 2))
        sx, sy = q(rng.uniform(2, 15, 2))
        parts.append((x0, y0, max(sx, 1.0), max(sy, 1.0)))
    h = float(rng.choice([0.2, 0.25, 0.3]))
    n_layers = int(rng.integers(2, 7))
    order = [(i, k) for k in range(n_layers) for i in range(len(parts))]
    if rng.random() < 0.5:                                   # one by one
        order = [(i, k) for i in range(len(parts)) for k in range(n_layers)]
    lines = ["G21", "G90", "M83"]
    for i, k in order:
        x0, y0, sx, sy = parts[i]
        z = round(h * (k + 1), 3)
        lines.append(f"; printing object p{i}")
        if rng.random() < 0.3 and k:                         # a dive through the material below
            lines.append(f"G1 Z{max(z - 1.0, 0.1):.3f} F3000")
            for _ in range(int(rng.integers(1, 4))):
                tx, ty = q(rng.uniform(15, 170, 2))
                lines.append(f"G1 X{tx:.3f} Y{ty:.3f} F9000")
        lines.append(f"G1 Z{z + 0.4:.3f} F3000")
        lines.append(f"G1 X{x0:.3f} Y{y0:.3f} F9000")
        lines.append(f"G1 Z{z:.3f} F3000")
        for x, y in ((x0 + sx, y0), (x0 + sx, y0 + sy), (x0, y0 + sy), (x0, y0)):
            lines.append(f"G1 X{x:.3f} Y{y:.3f} E0.3 F1800")
        for _ in range(int(rng.integers(0, 4))):
            a = q([x0, y0] + rng.uniform(0, 1, 2) * [sx, sy])
            b = q([x0, y0] + rng.uniform(0, 1, 2) * [sx, sy])
            lines.append(f"G1 X{a[0]:.3f} Y{a[1]:.3f} F9000")
            lines.append(f"G1 X{b[0]:.3f} Y{b[1]:.3f} E0.1 F1800")
        if rng.random() < 0.2:                               # a zero-length move
            lines += [f"G1 X{x0:.3f} Y{y0:.3f} F9000"] * 2
        lines.append(f"; stop printing object p{i}")
    feet = [PartFootprint(f"p{i}", np.array([(x0, y0), (x0 + sx, y0), (x0 + sx, y0 + sy), (x0, y0 + sy)]))
            for i, (x0, y0, sx, sy) in enumerate(parts) if rng.random() < 0.7]
    return "\n".join(lines) + "\n", feet


def _collisions(fn, machine, parsed, parts, cell_mm, max_violations):
    v = Verifier(machine, cell_mm=cell_mm, max_violations=max_violations)
    out, verdict = [], Verdict()
    fn(v, parsed, parts, out, verdict)
    return out, verdict.blocks, verdict.max_height_mm, verdict.truncated


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2 ** 31), st.sampled_from(["desktop", "odd", "bare"]), st.sampled_from([0.5, 0.7, 1.0]),
       st.sampled_from([None, 0.5, 1.0]), st.sampled_from([200, 3]))
def test_collision_check_equals_the_numpy_reference(seed, machine, cell_mm, grid_mm, max_violations):
    text, parts = _plate(seed, grid_mm)
    parsed = parse_gcode(text)
    m = {"desktop": DESKTOP, "odd": ODD, "bare": BARE}[machine]
    fast = _collisions(check_collisions, m, parsed, parts, cell_mm, max_violations)
    ref = _collisions(verify_reference.check_collisions, m, parsed, parts, cell_mm, max_violations)
    assert fast == ref


def test_the_random_plates_do_collide():
    """The plates above are not all clean: many seeds plant a dive through a printed part, and
    the nozzle, a box beside it and the spanning box all hit something."""
    hits, what = 0, set()
    for seed in range(30):
        text, parts = _plate(seed)
        out, *_ = _collisions(check_collisions, ODD, parse_gcode(text), parts, 0.5, 200)
        hits += bool(out)
        what |= {v.message.split(" at X")[0] for v in out}
    assert hits >= 10
    assert {"the nozzle", "head box 'side' (0.5 mm above the tip)", "head box 'gantry' (0.3 mm above the tip)"} <= what


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-5, 50)), min_size=2,
                max_size=12), st.sampled_from([0.25, 0.35, 0.5]))
def test_kernel_points_are_the_numpy_points(pts, step):
    """first_hits and raise_moves walk the very points of ``_samples`` (bit for bit)."""
    p = np.array(pts)
    start, end = p[:-1].copy(), p[1:].copy()
    rows = np.arange(len(start))
    r, xy, z = _samples(start, end, step)
    # a map higher than everything: every move's first point is its hit
    dmap = np.full((3, 3), 1e9)
    pos, hit = np.empty(len(rows), dtype=np.int64), np.empty((len(rows), 4))
    n = kern.first_hits(start, end, rows, step, 20000, dmap, False, 0.0, 0.0, 1.0, 0.0, 0.0, pos, hit)
    first = np.r_[0, np.flatnonzero(np.diff(r)) + 1]
    assert n == len(rows) and np.array_equal(hit[:, :2], xy[first]) and np.array_equal(hit[:, 2], z[first])
    # raising an empty grid with every point: the grid the numpy raise_to gives
    g1, g2 = _Grid(DESKTOP, 0.5), _Grid(DESKTOP, 0.5)
    part = np.zeros(len(start), dtype=np.int32)
    g1.raise_to(xy, z, part[r])
    g2.raise_moves(start, end, rows, step, part)
    assert np.array_equal(g1.h, g2.h) and np.array_equal(g1.owner, g2.owner) and g1.hmax == g2.hmax
    assert g1.dirty_since(0) == g2.dirty_since(0)


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast")
def test_cells_of_odd_values_are_numpys():
    g = _Grid(DESKTOP, 0.5)
    v = np.array([np.nan, np.inf, -np.inf, -1e30, 1e30, -3.2, 0.0, 17.26, 1e19, -1e19])
    xy = np.c_[v, v[::-1]]
    iy, ix = g.cells(xy)
    assert [kern._cell(x, g.x0, g.cell, g.nx) for x in v] == ix.tolist()
    assert [kern._cell(y, g.y0, g.cell, g.ny) for y in v[::-1]] == iy.tolist()


# -- the overhang check ------------------------------------------------------------------------


def _layers_gcode(seed: int, grid_mm: float | None) -> str:
    """Random polylines on a few layers (shared ends: samples at equal distances), some
    labelled as bridges or support, some without a ;WIDTH: label; sometimes no ;HEIGHT: labels
    and a last layer floating mm above the others (a bead height, and so a reach, of mm)."""
    rng = np.random.default_rng(seed)
    h = float(rng.choice([0.2, 0.3]))
    labels = rng.random() < 0.7
    lines = ["G21", "G90", "M83"]
    n = int(rng.integers(2, 6))
    for k in range(n):
        z = round(h * (k + 1) + (float(rng.uniform(1, 4)) if k == n - 1 and rng.random() < 0.3 else 0), 3)
        lines += [";LAYER_CHANGE", f";Z:{z:g}"] + ([f";HEIGHT:{h:g}"] if labels else []) + [f"G1 Z{z:g} F600"]
        for _ in range(int(rng.integers(1, 4))):
            label = rng.choice(["External perimeter", "Solid infill", "Bridge infill", "Support material"])
            lines.append(f";TYPE:{label}")
            if rng.random() < 0.7:
                lines.append(f";WIDTH:{rng.choice([0.42, 0.45, 0.5]):g}")
            p = rng.uniform(40, 48, 2)
            pts = [p]
            for _ in range(int(rng.integers(1, 6))):
                axis = [[1, 0], [0, 1], [1, 1]][int(rng.integers(0, 3))]     # along X, along Y, any
                p = p + rng.normal(0, 1.5, 2) * axis
                pts.append(p)
            pts = [np.round(np.asarray(q) / grid_mm) * grid_mm if grid_mm else np.round(q, 3) for q in pts]
            lines.append(f"G1 X{pts[0][0]:.3f} Y{pts[0][1]:.3f} F9000")
            for q in pts[1:]:
                lines.append(f"G1 X{q[0]:.3f} Y{q[1]:.3f} E{0.03 * (1 + rng.random()):.4f} F1800")
    return "\n".join(lines) + "\n"


def _report(parsed, monkeypatch, **judge):
    with monkeypatch.context() as mp:
        base = overhang._judge
        mp.setattr(overhang, "_judge", lambda *a: base(*a, **judge))
        return dataclasses.asdict(overhang.check_overhangs(parsed))


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2 ** 31), st.sampled_from([None, 0.1, 0.05, 0.2]))
def test_overhang_report_equals_the_ckdtree_reference(seed, grid_mm):
    parsed = parse_gcode(_layers_gcode(seed, grid_mm))
    with pytest.MonkeyPatch.context() as mp:
        assert _report(parsed, mp) == _report(parsed, mp, fast=False)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2 ** 31), st.sampled_from([None, 0.1]))
def test_points_left_to_the_ckdtree_code_get_its_answer(seed, grid_mm):
    """With a huge doubt band every point with a sample near it goes to the cKDTree fallback."""
    parsed = parse_gcode(_layers_gcode(seed, grid_mm))
    with pytest.MonkeyPatch.context() as mp:
        assert _report(parsed, mp, band=1e9) == _report(parsed, mp, fast=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-500, 500), st.floats(-500, 500)), min_size=2, max_size=10),
       st.sampled_from([0.1, 0.07, 0.2]))
def test_overhang_kernel_points_are_the_numpy_points(pts, step):
    p = np.array(pts)
    a, b = p[:-1].copy(), p[1:].copy()
    d = np.hypot(*(b - a).T)
    rows = np.arange(len(a))[::-1].copy()
    seg, ref = overhang._samples(a[rows], b[rows], step)
    got, srow, cells, grid, head, order = kern.level_samples(a, b, d, rows, step, -501.0, -502.0, 0.2, 0.5)
    assert np.array_equal(got, ref) and np.array_equal(srow, rows[seg])
    assert np.array_equal(cells, np.floor((ref - [-501.0, -502.0]) / 0.2).astype(np.int64))
    # every point once in the buckets, each in the bucket of its coordinates
    assert sorted(order.tolist()) == list(range(len(ref))) and head[-1] == len(ref)
    key = np.minimum(((ref - grid[:2]) / grid[2]).astype(np.int64), grid[3:5].astype(np.int64) - 1)
    assert np.array_equal(np.repeat(np.arange(len(head) - 1), np.diff(head)), (key[:, 1] * grid[3] + key[:, 0])[order])
    seg, mid, _ = overhang._pieces(a, b, 0.2)
    n_p = np.maximum(1, np.ceil(d / 0.2).astype(np.int64))
    k = np.arange(len(seg)) - (np.cumsum(n_p) - n_p)[seg]
    assert np.array_equal(np.array([kern.piece_point(a, b, s, j, n_p[s]) for s, j in zip(seg, k)]), mid)
    assert kern.pieces_min(a, b, n_p) == tuple(mid.min(axis=0))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31), st.sampled_from([0.05, 0.3, 1.0]))
def test_nearest_samples_on_a_lattice_are_the_trees(seed, bucket):
    """Samples and points on a lattice of 1/8 mm (distances tie exactly, samples repeat), each
    sample standing for a random move: the kernel's search of the 4 nearest samples, with its
    doubtful points handed to cKDTree, answers as cKDTree does for every point."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    pts = rng.integers(0, 16, (int(rng.integers(1, 60)), 2)) / 8.0
    a = rng.integers(0, 16, (8, 2)) / 8.0
    b = a + rng.integers(-4, 5, (8, 2)) / 8.0
    srow = rng.integers(0, 8, len(pts))
    xy = rng.integers(-2, 18, (200, 2)) / 8.0
    lim = rng.choice([0.125, 0.25, 0.3, 0.375], len(xy))
    bound = float(lim.max()) + overhang.SAMPLE_STEP_MM / 2
    ref = overhang._tree_found(xy, lim, [(cKDTree(pts), srow)], a, b, bound)
    state = np.zeros(len(xy), dtype=np.int8)
    kern.nearest_level(xy, lim, state, bound, overhang.SAMPLE_STEP_MM, kern.BAND, a, b, pts, srow,
                       *kern.bucket_points(pts, bucket))
    unsure = state == -1
    got = state == 1
    got[unsure] = overhang._tree_found(xy[unsure], lim[unsure], [(cKDTree(pts), srow)], a, b, bound)
    assert np.array_equal(got, ref)
    assert unsure.mean() < 0.5          # ties settled by the kernel when the tied samples agree
