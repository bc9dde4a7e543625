"""Regenerate the organic test meshes of this folder (smooth implicit blobs, marching cubes).

    PYTHONPATH=$PWD python tests/data/organic/generate.py

``critter.stl``: a round body (ellipsoid, 40 x 24 x 18 mm) on two short legs with small flat
feet and a head reaching forward over the bed: standing on its feet it needs tall support under
the body and the head; lying on its round back it needs little (no flat face: the bed contact is
a few mm^2). ``mushroom.stl``: a smooth cap (30 mm across) on a stalk: cap down needs no support,
cap up needs a ring of support under the cap. ``lumpy.stl``: a sphere deformed by smooth noise
(an organic part without any flat face). Every mesh is closed, in mm, bottom at z = 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from skimage.measure import marching_cubes

HERE = Path(__file__).resolve().parent


def smooth_union(ds, k: float = 2.0):
    """Polynomial smooth minimum of signed distances (blend radius k mm)."""
    d = ds[0]
    for e in ds[1:]:
        h = np.clip(0.5 + 0.5 * (e - d) / k, 0, 1)
        d = e * (1 - h) + d * h - k * h * (1 - h)
    return d


def ellipsoid(p, c, r):
    q = (p - np.asarray(c)) / np.asarray(r)
    return (np.linalg.norm(q, axis=-1) - 1) * min(r)


def capsule_z(p, c, r, z0, z1):
    x, y, z = p[..., 0] - c[0], p[..., 1] - c[1], np.clip(p[..., 2], z0, z1)
    return np.sqrt(x * x + y * y + (p[..., 2] - z) ** 2) - r


def mesh_of(sdf, lo, hi, step: float) -> trimesh.Trimesh:
    axes = [np.arange(a, b + step, step) for a, b in zip(lo, hi)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    d = sdf(g)
    v, f, _, _ = marching_cubes(d, 0.0, spacing=(step, step, step))
    m = trimesh.Trimesh(v + np.asarray(lo), f[:, ::-1], process=True)
    if m.volume < 0:
        m.invert()
    m.apply_translation([-m.bounds[:, 0].mean(), -m.bounds[:, 1].mean(), -m.bounds[0, 2]])
    return m


def critter(p):
    body = ellipsoid(p, (0, 0, 17), (20, 12, 9))
    head = ellipsoid(p, (22, 0, 22), (7, 7, 6))
    legs = [capsule_z(p, (x, 0, 0), 3.5, 0.0, 12.0) for x in (-10, 10)]
    d = smooth_union([body, head, *legs], 2.0)
    return np.maximum(d, -p[..., 2])           # flat feet: cut at z = 0


def mushroom(p):
    cap = ellipsoid(p, (0, 0, 22), (15, 15, 6))
    stalk = capsule_z(p, (0, 0), 4.0, 0.0, 20.0)
    d = smooth_union([cap, stalk], 1.5)
    return np.maximum(d, -p[..., 2])


def lumpy(p, seed: int = 3):
    rng = np.random.default_rng(seed)
    r = np.linalg.norm(p, axis=-1)
    d = r - 15.0
    for _ in range(6):
        k = rng.normal(size=3)
        k *= rng.uniform(0.12, 0.25) / np.linalg.norm(k)
        d += rng.uniform(1.0, 2.5) * np.sin(p @ k + rng.uniform(0, 6.3))
    return d


def main() -> None:
    meshes = {
        "critter": mesh_of(critter, (-24, -14, -1), (31, 14, 28), 1.3),
        "mushroom": mesh_of(mushroom, (-17, -17, -1), (17, 17, 30), 1.2),
        "lumpy": mesh_of(lumpy, (-22, -22, -22), (22, 22, 22), 1.4),
    }
    for name, m in meshes.items():
        assert m.is_watertight, name
        m.export(HERE / f"{name}.stl")
        print(name, len(m.faces), "faces", np.round(m.extents, 1), (HERE / f"{name}.stl").stat().st_size, "bytes")


if __name__ == "__main__":
    main()
