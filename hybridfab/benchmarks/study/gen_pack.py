"""Packing instances for studies: random rectangle sets on a bed, and JSON rectangle files.

JSON file format: ``{"sizes": [[w, h], ...], "bed_mm": [W, H], "margin_mm": m}`` (mm; only
``sizes`` is required).
"""

from __future__ import annotations

import json

import numpy as np

from hybridfab.benchmarks.harness import Instance
from hybridfab.benchmarks.study.generators import file_loader, generator
from hybridfab.errors import UserError


def _problem(sizes, bed_mm, margin_mm, cost):
    from formulations.pack import PackProblem  # the pack stage is optional until it lands

    return PackProblem(np.asarray(sizes, dtype=float), bed_mm=tuple(bed_mm), margin_mm=margin_mm,
                       cost=cost)


@generator("pack", "random_rectangles")
def random_rectangles(seed: int, n: int = 8, min_mm: float = 10.0, max_mm: float = 50.0,
                      bed_mm: tuple = (250.0, 210.0), margin_mm: float = 0.0, max_fill: float = 0.5,
                      metric: str = "chebyshev", cost=None) -> Instance:
    """n rectangles with sides uniform in [min_mm, max_mm], shrunk so they cover <= max_fill of the bed."""
    if n < 1:
        raise UserError(f"random rectangles need n >= 1, got {n}")
    if not (0 < min_mm <= max_mm):
        raise UserError(f"random rectangles need 0 < min_mm <= max_mm, got {min_mm}, {max_mm}")
    if not (0 < max_fill <= 1):
        raise UserError(f"max_fill must be in (0, 1], got {max_fill}")
    rng = np.random.default_rng(seed)
    sizes = rng.uniform(min_mm, max_mm, size=(n, 2))
    usable = (bed_mm[0] - 2 * margin_mm) * (bed_mm[1] - 2 * margin_mm)
    area = float(np.prod(sizes, axis=1).sum())
    if area > max_fill * usable:  # keep the instance comfortably feasible
        sizes *= np.sqrt(max_fill * usable / area)
    sizes = np.round(sizes, 1)
    return Instance("", _problem(sizes, bed_mm, margin_mm, cost or metric), size=n)


@file_loader("pack", (".json",))
def rectangles_file(path: str, metric: str = "chebyshev", cost=None) -> Instance:
    """A JSON rectangle set: sizes, optional bed_mm and margin_mm."""
    try:
        data = json.loads(open(path, encoding="utf-8").read())
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: not a readable JSON rectangle set ({exc})") from None
    if not isinstance(data, dict) or "sizes" not in data:
        raise UserError(f"{path}: expected a JSON object with 'sizes': [[w, h], ...]")
    sizes = data["sizes"]
    return Instance("", _problem(sizes, data.get("bed_mm", (250.0, 210.0)), float(data.get("margin_mm", 0.0)),
                                 cost or metric), size=len(sizes))
