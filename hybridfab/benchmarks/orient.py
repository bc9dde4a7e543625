"""Orient benchmark instances: mesh files (STL, OBJ, 3MF), objective from ``--orient-objective``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formulations.orient import OBJECTIVES, OrientProblem
from hybridfab.benchmarks.harness import Instance
from hybridfab.mesh import load_mesh

STAGE = "orient"
DESCRIPTION = "mesh files (default: the bundled example and test meshes)"


def add_arguments(group) -> None:
    group.add_argument("--orient-objective", default="robust",
                       choices=list(OBJECTIVES),
                       help="orient: objective (default robust)")


def default_instances() -> list[str]:
    root = Path(__file__).resolve().parents[2]
    seen, out = set(), []
    for folder in (root / "examples" / "layout", root / "tests" / "data" / "layout"):
        for p in sorted(folder.glob("*.stl")):
            if p.name not in seen:
                seen.add(p.name)
                out.append(str(p))
    return out


def load_instance(path: str, objective: str = "robust") -> Instance:
    lm = load_mesh(path)
    m = lm.mesh
    problem = OrientProblem(np.asarray(m.vertices), np.asarray(m.faces), objective, name=lm.name)
    return Instance(name=lm.name, problem=problem, size=len(m.faces), meta={"objective": objective})


def load_instances(paths, args=None) -> list[Instance]:
    objective = getattr(args, "orient_objective", "robust")
    return [load_instance(str(p), objective) for p in paths]
