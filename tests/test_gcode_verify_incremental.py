"""The verifier's incrementally updated head-box height maps equal a full recomputation."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.gcode.verify import _dilate, _Dilations, _Grid
from hybridfab.machine import HeadBox, load_machine


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31), st.integers(1, 12))
def test_incremental_dilation_equals_full(seed, n_raises):
    rng = np.random.default_rng(seed)
    grid = _Grid(load_machine("desktop"), 2.0)
    boxes = [HeadBox(name="a", x_min_mm=-20, x_max_mm=20, y_min_mm=-20, y_max_mm=20, z_min_mm=0),
             HeadBox(name="b", x_min_mm=5, x_max_mm=30, y_min_mm=-8, y_max_mm=-2, z_min_mm=3),
             HeadBox(name="g", spans_x=True, y_min_mm=-20, y_max_mm=20, z_min_mm=20)]
    dil = _Dilations(grid)
    for _ in range(n_raises):
        if rng.random() < 0.5:
            c = rng.uniform([0, 0], [250, 210])
            xy = c + rng.normal(0, 6, (int(rng.integers(1, 40)), 2))
            grid.raise_to(xy, rng.uniform(0, 50, len(xy)), np.zeros(len(xy), dtype=np.int64))
        else:
            mask = np.zeros_like(grid.h, dtype=bool)
            y, x = rng.integers(0, grid.ny - 10), rng.integers(0, grid.nx - 10)
            mask[y:y + int(rng.integers(1, 10)), x:x + int(rng.integers(1, 10))] = True
            grid.raise_mask(mask, float(rng.uniform(0, 50)), 1)
        for box in boxes:
            if rng.random() < 0.7:
                assert np.array_equal(dil.get(box), _dilate(grid, box)), box.name
