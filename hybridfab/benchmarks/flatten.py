"""Flatten benchmark instances for ``hybridfab bench flatten``.

Specs: ``wave:N[:AMPLITUDE]`` (the thesis wave on an N × N grid), ``hemisphere`` (145 v / 264 f),
``sphere_cap:DEGREES``, ``cylinder``, ``cone``, ``patch:MESH:X,Y,Z:R`` (the faces of MESH within
R mm of the point nearest (X, Y, Z), e.g. a Moai face patch), or a mesh file that is itself a disk.
Each row's ``extra["metrics"]`` holds the frozen distortion metrics (len/ang/area errors, flips,
boundary_simple, scale); the objective is the EBF energy (eq. 4-12).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formulations.errors import InvalidProblem
from formulations.flatten import FlattenProblem
from formulations.flatten import meshes as M
from hybridfab.benchmarks.harness import Instance
from hybridfab.errors import UserError

STAGE = "flatten"
DESCRIPTION = "wave:N[:AMP], hemisphere, sphere_cap:DEG, cylinder, cone, patch:MESH:X,Y,Z:R or a disk mesh"

_ROOT = Path(__file__).resolve().parents[2]


def default_instances() -> list[str]:
    moai = _ROOT / "tests" / "data" / "flatten" / "moai.stl"
    out = ["wave:20", "hemisphere", "wave:161"]
    if moai.is_file():
        out += [f"patch:{moai}:0,17,45:10", f"patch:{moai}:16,0,45:18"]
    return out


def _mesh_arrays(path: str):
    from hybridfab.mesh import load_mesh

    loaded = load_mesh(path, process=Path(path).suffix.lower() == ".stl")
    return np.asarray(loaded.mesh.vertices, float), np.asarray(loaded.mesh.faces, np.int64)


def _parse(spec: str):
    kind, _, rest = spec.partition(":")
    try:
        if kind == "wave":
            parts = rest.split(":") if rest else ["20"]
            n = int(parts[0])
            amp = float(parts[1]) if len(parts) > 1 else 0.2
            return f"wave{n}" + (f"_a{amp:g}" if len(parts) > 1 else ""), M.wave(n, amp)
        if kind == "hemisphere" and not rest:
            return "hemisphere", M.hemisphere()
        if kind == "sphere_cap":
            return f"cap{float(rest):g}", M.sphere_cap(40.0, np.deg2rad(float(rest)))
        if kind == "cylinder" and not rest:
            return "cylinder", M.cylinder_strip()
        if kind == "cone" and not rest:
            return "cone", M.cone_strip()
        if kind == "patch":
            path, xyz, radius = rest.rsplit(":", 2)
            center = np.array([float(c) for c in xyz.split(",")])
            v, f = _mesh_arrays(path)
            c = v[np.argmin(np.linalg.norm(v - center, axis=1))]
            return f"{Path(path).stem}_{xyz}_r{float(radius):g}", M.cut_patch(v, f, c, float(radius))
    except ValueError:
        raise UserError(f"bad flatten instance {spec!r}; see `hybridfab bench --help` for the specs") from None
    if Path(spec).is_file():
        return Path(spec).stem, _mesh_arrays(spec)
    raise UserError(f"unknown flatten instance {spec!r}; use {DESCRIPTION}")


def load_instance(spec: str) -> Instance:
    name, (v, f) = _parse(spec)
    try:
        problem = FlattenProblem(v, f, name=name)
    except InvalidProblem as exc:
        raise UserError(f"{spec}: {exc}") from None
    return Instance(name=name, problem=problem, size=problem.n_faces,
                    meta={"n_vertices": problem.n, "n_faces": problem.n_faces, "n_holes": problem.n_holes})


def load_instances(paths, args=None) -> list[Instance]:
    return [load_instance(str(p)) for p in paths]
