"""Flattening instances for studies: the thesis' parametric patches and mesh files.

Generators wrap :mod:`formulations.flatten.meshes` (hemisphere, wave, cylinder and cone strips,
sphere cap); ``noise_rel`` jitters every vertex by a seeded fraction of the mean edge length so
that seeds give distinct, non-developable instances.
"""

from __future__ import annotations

import numpy as np

from formulations.flatten import FlattenProblem
from formulations.flatten import meshes as shapes
from hybridfab.benchmarks.harness import Instance
from hybridfab.benchmarks.study.generators import file_loader, generator
from hybridfab.errors import UserError


def _instance(v, f, seed: int, noise_rel: float, weights: str, cost) -> Instance:
    if noise_rel < 0:
        raise UserError(f"noise_rel must be >= 0, got {noise_rel}")
    v = np.array(v, dtype=float)
    if noise_rel > 0:
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        h = float(np.mean(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)))
        v += np.random.default_rng(seed).normal(0.0, noise_rel * h, size=v.shape)
    return Instance("", FlattenProblem(v, f, weights=weights, cost=cost), size=len(v))


@generator("flatten", "hemisphere")
def hemisphere(seed: int, radius_mm: float = 1.0, noise_rel: float = 0.0, weights: str = "uniform",
               cost=None) -> Instance:
    """The thesis' hemisphere (Table 13): 145 vertices / 264 faces."""
    return _instance(*shapes.hemisphere(radius_mm), seed, noise_rel, weights, cost)


@generator("flatten", "wave")
def wave(seed: int, n: int = 20, amplitude: float = 0.2, scale_mm: float = 1.0, noise_rel: float = 0.0,
         weights: str = "uniform", cost=None) -> Instance:
    """Height field z = a sin(pi x) cos(pi y) on n x n vertices (thesis Table 14 at n = 20)."""
    return _instance(*shapes.wave(n, amplitude, scale_mm), seed, noise_rel, weights, cost)


@generator("flatten", "sphere_cap")
def sphere_cap(seed: int, radius_mm: float = 40.0, max_polar_deg: float = 50.0, n_rings: int = 10,
               n_per_ring: int = 48, noise_rel: float = 0.0, weights: str = "uniform", cost=None) -> Instance:
    """A spherical cap: a pole and n_rings rings of n_per_ring vertices."""
    v, f = shapes.sphere_cap(radius_mm, np.deg2rad(max_polar_deg), n_rings, n_per_ring)
    return _instance(v, f, seed, noise_rel, weights, cost)


@generator("flatten", "cylinder_strip")
def cylinder_strip(seed: int, radius_mm: float = 30.0, angle_deg: float = 120.0, length_mm: float = 60.0,
                   n_along: int = 13, n_around: int = 17, noise_rel: float = 0.0, weights: str = "uniform",
                   cost=None) -> Instance:
    """Part of a cylinder (developable: energy 0 is reachable without noise)."""
    v, f = shapes.cylinder_strip(radius_mm, np.deg2rad(angle_deg), length_mm, n_along, n_around)
    return _instance(v, f, seed, noise_rel, weights, cost)


@generator("flatten", "cone_strip")
def cone_strip(seed: int, r_min_mm: float = 10.0, r_max_mm: float = 60.0, slope_deg: float = 30.0,
               angle_deg: float = 120.0, n_radial: int = 11, n_around: int = 17, noise_rel: float = 0.0,
               weights: str = "uniform", cost=None) -> Instance:
    """Part of a cone (developable: energy 0 is reachable without noise)."""
    v, f = shapes.cone_strip(r_min_mm, r_max_mm, np.deg2rad(slope_deg), np.deg2rad(angle_deg), n_radial,
                             n_around)
    return _instance(v, f, seed, noise_rel, weights, cost)


@file_loader("flatten", (".stl", ".obj", ".ply", ".off"))
def patch_file(path: str, weights: str = "uniform", cost=None) -> Instance:
    """An open surface patch (a topological disk) from a mesh file."""
    import trimesh

    try:
        m = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise UserError(f"{path}: cannot read the mesh ({exc})") from None
    return Instance("", FlattenProblem(np.asarray(m.vertices), np.asarray(m.faces), weights=weights, cost=cost),
                    size=len(m.vertices))


@generator("flatten", "patch")
def patch(seed: int, mesh: str = "", point: tuple = (0.0, 0.0, 0.0), radius_mm: float = 10.0,
          noise_rel: float = 0.0, weights: str = "uniform", cost=None) -> Instance:
    """The faces of a mesh file within radius_mm of its vertex nearest ``point`` (a disk patch,
    e.g. a face of the Moai); ``mesh`` is a path (absolute, or relative to the working folder);
    ``noise_rel`` jitters it by a seeded fraction of the mean edge length."""
    from pathlib import Path

    import trimesh

    if not mesh or not Path(mesh).is_file():
        raise UserError(f"patch: no mesh file {mesh!r}")
    m = trimesh.load(mesh, force="mesh", process=True)
    v, f = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    c = v[np.argmin(np.linalg.norm(v - np.asarray(point, float), axis=1))]
    pv, pf = shapes.cut_patch(v, f, c, float(radius_mm))
    return _instance(pv, pf, seed, noise_rel, weights, cost)
