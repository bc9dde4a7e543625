"""``hybridfab flatten MESH``: flatten a surface patch to the plane (thesis §4.2).

Writes the flattened mesh as an OBJ whose vertices are (u, v, 0) in millimetres, in the input's
vertex order, with the input's faces; prints the distortion metrics and the Result.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

JSON_KEYS = ("len_err", "ang_err", "area_err", "flips", "boundary_simple", "scale", "status", "wall_time_s")


def register(sub) -> None:
    p = sub.add_parser("flatten", help="flatten a surface patch (OBJ out: u, v, 0 in mm)",
                       description="Flatten a triangulated surface patch (a topological disk, holes "
                                   "allowed) to the plane and report its length, angle and area "
                                   "distortion. Solvers: see `hybridfab solvers --stage flatten`.")
    p.add_argument("mesh", help="the patch: OBJ, PLY or OFF (vertices are not merged, so cut seams "
                                "stay open); STL is accepted but its vertices are merged")
    p.add_argument("--solver", help="solver name (default: the chain arap, then lscm)")
    p.add_argument("--time-limit", type=float, default=30.0, metavar="S", help="seconds per solver (30)")
    p.add_argument("--weights", default="uniform", help="EBF edge weights: uniform, inv_length, inv_length2")
    p.add_argument("--scale", type=float, default=1.0, help="unit factor applied to the mesh (25.4: inches)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", metavar="FLAT.obj", help="write the flattened mesh here")
    p.add_argument("--plot", metavar="FILE.png", help="plot of the flattened mesh coloured by area error")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _load(path: str, scale: float):
    import numpy as np

    from hybridfab.errors import UserError
    from hybridfab.mesh import load_mesh

    merge = Path(path).suffix.lower() == ".stl"   # STL has no shared vertices: merging is the only topology
    loaded = load_mesh(path, scale=scale, process=merge)
    for w in loaded.warnings:
        if "degenerate" in w:
            raise UserError(f"{path}: {w.replace(' removed', '')}; remove or repair them first "
                            "(the flattened OBJ keeps the input's faces)")
    mesh = loaded.mesh
    notes = [w for w in loaded.warnings if "not watertight" not in w]   # a patch never is
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64), notes


def write_obj(path: str | Path, uv, faces) -> Path:
    """OBJ with vertices (u, v, 0) in mm and 1-based faces."""
    from hybridfab.output import write_text

    lines = [f"# hybridfab flatten: {len(uv)} vertices (u v 0, mm), {len(faces)} faces"]
    lines += [f"v {u:.9g} {v:.9g} 0" for u, v in uv]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return write_text(path, "\n".join(lines) + "\n")


def run(args) -> int:
    from formulations.errors import InvalidProblem
    from formulations.flatten import FlattenProblem, distortion
    from hybridfab.driver import DEFAULT_CHAINS, Driver, StagePlan
    from hybridfab.errors import UserError
    from hybridfab.output import output_file

    for target in (args.out, args.plot):
        if target:
            output_file(target)   # fail before flattening, not after
    vertices, faces, warnings = _load(args.mesh, args.scale)
    try:
        problem = FlattenProblem(vertices, faces, weights=args.weights, name=Path(args.mesh).stem)
    except InvalidProblem as exc:
        raise UserError(f"{args.mesh}: {exc}") from None
    chain = (args.solver,) if args.solver else DEFAULT_CHAINS["flatten"]
    driver = Driver({"flatten": StagePlan("flatten", chain, args.time_limit, seed=args.seed)})
    res = driver.solve("flatten", problem)
    attempts = driver.log.calls[-1].attempts
    metrics = distortion(vertices, faces, res.solution) if res.solution is not None else {}
    if args.out and res.solution is not None:
        write_obj(args.out, res.solution, faces)
    if args.plot and res.solution is not None:
        from hybridfab.report.flatten_plot import plot_flattening

        plot_flattening(vertices, faces, res.solution, args.plot,
                        title=f"{problem.name}: {res.solver}, area error")
    ok = res.status.has_solution
    if args.json:
        out = {k: metrics.get(k) for k in JSON_KEYS[:6]}
        out.update({k: v for k, v in metrics.items() if k not in out})
        out.update({"status": res.status.value, "wall_time_s": res.wall_time_s, "solver": res.solver,
                    "objective": res.objective, "stop_reason": res.stop_reason, "n_vertices": problem.n,
                    "n_faces": problem.n_faces, "n_holes": problem.n_holes, "out": args.out,
                    "plot": args.plot, "warnings": warnings,
                    "attempts": [{"solver": a.solver, "status": a.status.value, "wall_time_s": a.wall_time_s}
                                 for a in attempts]})
        if not ok:
            out["log"] = res.log[-2000:]
        print(json.dumps(out, indent=1))
    else:
        for w in warnings:
            print(f"warning: {w}", file=sys.stderr)
        print(f"{problem.name}: {problem.n} vertices, {problem.n_faces} faces, {problem.n_holes} holes")
        print(res.summary())
        if metrics:
            print(f"length error {metrics['len_err']:.5f} (max {metrics['len_err_max']:.4f})  "
                  f"angle error {metrics['ang_err']:.5f} rad (max {metrics['ang_err_max']:.4f})  "
                  f"area error {metrics['area_err']:.5f} (max {metrics['area_err_max']:.4f})")
            print(f"flips {metrics['flips']}  boundary simple {metrics['boundary_simple']}  "
                  f"scale {metrics['scale']:.6f}")
        if not ok and res.log:
            print(res.log.strip().splitlines()[-1])
        if args.out and res.solution is not None:
            print(f"wrote {args.out}")
        if args.plot and res.solution is not None:
            print(f"wrote {args.plot}")
    return 0 if ok else 1
