"""TSP instances for studies: random points (uniform or clustered, 2D/3D) and TSPLIB files."""

from __future__ import annotations

import numpy as np

from formulations.tsp import TourProblem
from hybridfab.benchmarks.harness import Instance
from hybridfab.benchmarks.study.generators import file_loader, generator
from hybridfab.errors import UserError


def random_point_set(rng: np.random.Generator, n: int, distribution: str, dims: int, size_mm: float,
                     clusters: int) -> np.ndarray:
    """(n, dims) float, mm: uniform in the cube, or Gaussian blobs around random centres."""
    if n < 2:
        raise UserError(f"random points need n >= 2, got {n}")
    if dims not in (2, 3):
        raise UserError(f"random points need dims 2 or 3, got {dims}")
    if distribution == "uniform":
        return rng.uniform(0.0, size_mm, size=(n, dims))
    if distribution == "clustered":
        k = max(1, min(int(clusters), n))
        centres = rng.uniform(0.1 * size_mm, 0.9 * size_mm, size=(k, dims))
        which = rng.integers(0, k, size=n)
        spread = size_mm / (4.0 * np.sqrt(k))
        return np.clip(centres[which] + rng.normal(0.0, spread, size=(n, dims)), 0.0, size_mm)
    raise UserError(f"unknown point distribution {distribution!r}; known: 'uniform', 'clustered'")


@generator("tsp", "random_points")
def random_points(seed: int, n: int = 20, distribution: str = "uniform", dims: int = 2,
                  size_mm: float = 100.0, clusters: int = 5, closed: bool = True,
                  metric: str = "euclidean", cost=None) -> Instance:
    """Random points in a cube of side size_mm: 'uniform' or 'clustered' (Gaussian blobs)."""
    pts = random_point_set(np.random.default_rng(seed), n, distribution, dims, size_mm, clusters)
    return Instance("", TourProblem(points=pts, metric=cost or metric, closed=closed), size=n)


@file_loader("tsp", (".tsp",))
def tsplib_file(path: str, closed: bool = True, cost=None) -> Instance:
    """A TSPLIB file (its known optimum from OPTIMA.md, a .opt sidecar or the comment)."""
    from formulations.tsp.tsplib import read_tsplib

    p = read_tsplib(path, closed=closed)
    if cost is not None:
        if p.points is None:
            raise UserError(f"{path}: a custom cost needs coordinates, the file gives a matrix")
        return Instance("", TourProblem(points=p.points, metric=cost, closed=closed), size=p.n)
    return Instance("", p, size=p.n, known_optimum=p.optimum)
