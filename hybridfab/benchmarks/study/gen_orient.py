"""Orientation instances for studies: trimesh primitives in a random pose, and mesh files."""

from __future__ import annotations

import numpy as np

from hybridfab.benchmarks.harness import Instance
from hybridfab.benchmarks.study.generators import file_loader, generator
from hybridfab.errors import UserError

SHAPES = ("box", "cylinder", "cone", "capsule", "icosphere", "annulus")


def _problem(vertices, faces, objective, cost):
    from formulations.orient import OrientProblem  # the orient stage is optional until it lands

    return OrientProblem(np.asarray(vertices, dtype=float), np.asarray(faces), objective_name=cost or objective)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@generator("orient", "primitive")
def primitive(seed: int, shape: str = "box", size_mm: float = 40.0, aspect: float = 2.0,
              random_pose: bool = True, objective: str = "robust", cost=None) -> Instance:
    """A box, cylinder, cone, capsule, icosphere or annulus (size_mm, height = aspect * size), randomly rotated."""
    import trimesh

    s, h = float(size_mm), float(size_mm) * float(aspect)
    makers = {
        "box": lambda: trimesh.creation.box(extents=(s, s * 0.7, h)),
        "cylinder": lambda: trimesh.creation.cylinder(radius=s / 2, height=h, sections=48),
        "cone": lambda: trimesh.creation.cone(radius=s / 2, height=h, sections=48),
        "capsule": lambda: trimesh.creation.capsule(height=h, radius=s / 2, count=(24, 24)),
        "icosphere": lambda: trimesh.creation.icosphere(subdivisions=3, radius=s / 2),
        "annulus": lambda: trimesh.creation.annulus(r_min=s / 4, r_max=s / 2, height=h, sections=48),
    }
    if shape not in makers:
        raise UserError(f"unknown primitive shape {shape!r}; known: {', '.join(SHAPES)}")
    m = makers[shape]()
    v = np.asarray(m.vertices, dtype=float)
    if random_pose:
        v = v @ _random_rotation(np.random.default_rng(seed)).T
    return Instance("", _problem(v, m.faces, objective, cost), size=len(m.faces))


@file_loader("orient", (".stl", ".obj", ".3mf", ".ply", ".off"))
def mesh_file(path: str, objective: str = "robust", scale: float = 1.0, cost=None) -> Instance:
    """A part mesh (validated by hybridfab.mesh.load_mesh)."""
    from hybridfab.mesh import load_mesh

    m = load_mesh(path, scale=scale).mesh
    return Instance("", _problem(m.vertices, m.faces, objective, cost), size=len(m.faces))
