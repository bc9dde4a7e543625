"""Pack benchmark instances: ``random:N[:SEED]`` -- N rectangles of 20-60 mm (integers, seeded)
on the 250 x 210 mm bed with 3 mm margins, the tour metric from ``--pack-metric``."""

from __future__ import annotations

import numpy as np

from formulations.pack import PackProblem
from hybridfab.benchmarks.harness import Instance
from hybridfab.errors import UserError

STAGE = "pack"
DESCRIPTION = "random:N[:SEED] rectangles on the 250 x 210 mm bed, 3 mm margins"
BED_MM = (250.0, 210.0)
MARGIN_MM = 3.0


def add_arguments(group) -> None:
    group.add_argument("--pack-metric", default="chebyshev",
                       choices=["chebyshev", "manhattan", "euclidean", "time"],
                       help="pack: tour metric over the rectangle centres (default chebyshev)")


def default_instances() -> list[str]:
    return ["random:5", "random:10", "random:20"]


def rectangles(n: int, seed: int = 0) -> np.ndarray:
    """(n, 2) sizes in mm, the same generator as bench/bench_layout.py."""
    return np.random.default_rng(seed + n).integers(20, 61, size=(n, 2)).astype(float)


def load_instance(spec: str, metric: str = "chebyshev") -> Instance:
    parts = spec.split(":")
    if parts[0] != "random" or len(parts) not in (2, 3):
        raise UserError(f"bad pack instance {spec!r}; write random:N or random:N:SEED")
    try:
        n = int(parts[1])
        seed = int(parts[2]) if len(parts) > 2 else 0
    except ValueError:
        raise UserError(f"bad pack instance {spec!r}; write random:N or random:N:SEED") from None
    if n < 1:
        raise UserError(f"a pack instance needs at least one rectangle, got {n}")
    name = f"pack{n}_s{seed}_{metric}"
    problem = PackProblem(rectangles(n, seed), bed_mm=BED_MM, margin_mm=MARGIN_MM, cost=metric,
                          names=tuple(f"r{i}" for i in range(n)))
    return Instance(name=name, problem=problem, size=n, meta={"metric": metric})


def load_instances(paths, args=None) -> list[Instance]:
    metric = getattr(args, "pack_metric", "chebyshev")
    return [load_instance(str(p), metric) for p in paths]
