"""The emitter writes a whole path exactly as it writes the path's moves one by one."""

from __future__ import annotations

import numpy as np
import pytest

from hybridfab.gcode.writer import GCodeEmitter, fmt, fmt_list
from hybridfab.machine import load_machine
from hybridfab.toolpath import Path
from hybridfab.toolpath.features import Feature


def _by_moves(em: GCodeEmitter, path: Path) -> None:
    """The per-move reference of :meth:`GCodeEmitter._segments`."""
    for k in range(path.n_segments):
        w = path.width_mm[k]
        if not path.is_travel and w > 0 and (em._width is None or abs(w - em._width) > 1e-6):
            em.comment(f"WIDTH:{fmt(w, 4)}")
            em._width = float(w)
        em.move(path.xyz[k + 1], float(path.e_mm[k]), float(path.feed_mm_s[k]))


@pytest.mark.parametrize("relative_e", [True, False])
def test_path_equals_its_moves(relative_e):
    rng = np.random.default_rng(3)
    machine = load_machine("desktop")
    fast, ref = (GCodeEmitter(machine, relative_e=relative_e) for _ in range(2))
    for em in (fast, ref):
        em.pos[:] = (10.0, 10.0, 0.2)
    for _ in range(30):
        n = int(rng.integers(1, 40))
        xyz = np.cumsum(rng.choice([0.0, 0.0004, 1.2345678], (n + 1, 3)) * rng.choice([-1, 1], (n + 1, 3)), axis=0)
        xyz += fast.pos
        e = np.where(rng.random(n) < 0.2, 0.0, rng.normal(0.05, 0.1, n))
        feed = rng.choice([30.0, 30.0 + 1e-12, 45.5], n)
        width = rng.choice([0.0, 0.45, 0.45 + 1e-7, 0.6], n)
        p = Path(xyz, e, feed, Feature.PERIMETER if rng.random() < 0.7 else Feature.TRAVEL, width, 0.2)
        fast.path(p)
        for line in p.before:
            ref.raw(line)
        if not np.allclose(ref.pos, p.start, atol=5e-4):
            ref.travel_to(p.start)
        if not p.is_travel:
            ref.unretract()
            if p.label != ref._label:
                ref.comment(f"TYPE:{p.label}")
                ref._label = p.label
        _by_moves(ref, p)
    assert fast.text() == ref.text()
    assert np.array_equal(fast.pos, ref.pos) and fast.e == ref.e and fast.feed_mm_s == ref.feed_mm_s
    assert fast.retracted_mm == pytest.approx(ref.retracted_mm, abs=1e-12)


def test_fmt_list_matches_fmt():
    vals = [0.0, -0.0, 1.5, -0.00004, 2.0004999, 1e-9, -1e-9, 123.456789, 7.0]
    for d in (3, 5):
        assert fmt_list(vals, d) == [fmt(v, d) for v in vals]
