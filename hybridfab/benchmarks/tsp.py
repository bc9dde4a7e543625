"""TSP benchmark instances: TSPLIB files, or ``random:N[:SEED]`` for N uniform points in a
1000 x 1000 square (euclidean, float costs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formulations.tsp import TourProblem
from formulations.tsp.tsplib import read_tsplib
from hybridfab.benchmarks.harness import Instance
from hybridfab.errors import UserError

STAGE = "tsp"
DESCRIPTION = "TSPLIB files (.tsp) or random:N[:SEED]"


def add_arguments(group) -> None:
    group.add_argument("--open", action="store_true", help="tsp: solve open paths instead of closed tours")


def default_instances() -> list[str]:
    root = Path(__file__).resolve().parents[2] / "examples" / "tsp"
    return [str(p) for p in sorted(root.glob("*.tsp"))]


def load_instance(spec: str, *, closed: bool = True) -> Instance:
    if spec.startswith("random:"):
        parts = spec.split(":")
        try:
            n = int(parts[1])
            seed = int(parts[2]) if len(parts) > 2 else 0
        except (ValueError, IndexError):
            raise UserError(f"bad random instance {spec!r}; write random:N or random:N:SEED") from None
        pts = np.random.default_rng(seed).random((n, 2)) * 1000
        name = f"random{n}_s{seed}"
        problem = TourProblem(points=pts, closed=closed, name=name)
        return Instance(name=name, problem=problem, size=n)
    problem = read_tsplib(spec, closed=closed)
    return Instance(name=problem.name or Path(spec).stem, problem=problem, known_optimum=problem.optimum,
                    size=problem.n)


def load_instances(paths, args=None) -> list[Instance]:
    closed = not getattr(args, "open", False)
    return [load_instance(str(p), closed=closed) for p in paths]
