"""``hybridfab bench STAGE ...``: a one-stage study built from the command line, run by the study
runner (:func:`~hybridfab.benchmarks.study.sweep.run_sweep`) and reported by ``hybridfab report``.

Instance arguments per stage (files are any file the stage's loaders read, see
``hybridfab bench --help``):

``tsp``         TSPLIB files, ``random:N[:SEED]`` (N uniform points in a 1000 mm square)
``pack``        JSON rectangle sets, ``random:N[:SEED]`` (N rectangles of 20-60 mm on the 250 x
                210 mm bed, 3 mm margins)
``orient``      mesh files, ``primitive:SHAPE[:SEED]`` (a trimesh primitive in a random pose)
``flatten``     disk mesh files, ``wave:N[:AMPLITUDE]``, ``hemisphere``, ``sphere_cap:DEGREES``,
                ``cylinder``, ``cone``, ``patch:MESH:X,Y,Z:R``
``transition``  JSON transitions, ``random[:N_VIA][:SEED]``
"""

from __future__ import annotations

from pathlib import Path

from hybridfab.benchmarks.study.spec import InstanceSet, SolverEntry, StageSettings, Study, StudyHeader
from hybridfab.errors import UserError

_ROOT = Path(__file__).resolve().parents[3]

STAGES = {
    "tsp": "TSPLIB files or random:N[:SEED]",
    "pack": "JSON rectangle sets or random:N[:SEED]",
    "orient": "mesh files or primitive:SHAPE[:SEED]",
    "flatten": "disk meshes, wave:N[:AMP], hemisphere, sphere_cap:DEG, cylinder, cone, patch:MESH:X,Y,Z:R",
    "transition": "JSON transitions or random[:N_VIA][:SEED]",
}


def default_instances(stage: str) -> list[str]:
    if stage == "tsp":
        return [str(p) for p in sorted((_ROOT / "examples" / "tsp").glob("*.tsp"))]
    if stage == "pack":
        return ["random:5", "random:10", "random:20"]
    if stage == "orient":
        seen, out = set(), []
        for folder in (_ROOT / "examples" / "layout", _ROOT / "tests" / "data" / "layout"):
            for p in sorted(folder.glob("*.stl")):
                if p.name not in seen:
                    seen.add(p.name)
                    out.append(str(p))
        return out
    if stage == "flatten":
        out = ["wave:20", "hemisphere", "wave:161"]
        moai = _ROOT / "tests" / "data" / "flatten" / "moai.stl"
        if moai.is_file():
            out += [f"patch:{moai}:0,17,45:10", f"patch:{moai}:16,0,45:18"]
        return out
    return ["random:0:0", "random:2:1", "random:4:2"]


def _ints(parts: list[str], spec: str, n: int) -> list[int]:
    try:
        vals = [int(p) for p in parts[:n]]
    except ValueError:
        raise UserError(f"bad instance {spec!r}: expected integers after the colon") from None
    return vals


def instance_set(stage: str, spec: str, args) -> InstanceSet:
    """One command-line instance argument as an instance set of the study."""
    kind, _, rest = spec.partition(":")
    parts = rest.split(":") if rest else []
    if stage == "tsp" and kind == "random" and parts:
        n, *seed = _ints(parts, spec, 2)
        return InstanceSet(stage, generator="random_points", name=f"random{n}", seeds=(seed[0] if seed else 0,),
                           params={"n": n, "size_mm": 1000.0, "closed": not getattr(args, "open", False)})
    if stage == "pack" and kind == "random" and parts:
        n, *seed = _ints(parts, spec, 2)
        return InstanceSet(stage, generator="random_rectangles", name=f"pack{n}", seeds=(seed[0] if seed else 0,),
                           params={"n": n, "min_mm": 20.0, "max_mm": 60.0, "margin_mm": 3.0,
                                   "metric": getattr(args, "pack_metric", "chebyshev")})
    if stage == "orient" and kind == "primitive" and parts:
        seed = _ints(parts[1:], spec, 1) if len(parts) > 1 else [0]
        return InstanceSet(stage, generator="primitive", name=parts[0], seeds=(seed[0],),
                           params={"shape": parts[0], "objective": getattr(args, "orient_objective", "robust")})
    if stage == "transition" and kind == "random":
        n_via, *seed = _ints(parts, spec, 2) if parts else [0]
        return InstanceSet(stage, generator="random_transition", name=f"transition-via{n_via}",
                           seeds=(seed[0] if seed else 0,), params={"n_via": n_via})
    if stage == "flatten" and not Path(spec).is_file():
        try:
            if kind == "wave":
                p = {"n": int(parts[0]) if parts else 20}
                if len(parts) > 1:
                    p["amplitude"] = float(parts[1])
                return InstanceSet(stage, generator="wave", name=f"wave{p['n']}", params=p)
            if kind in ("hemisphere", "cylinder", "cone") and not parts:
                gen = {"hemisphere": "hemisphere", "cylinder": "cylinder_strip", "cone": "cone_strip"}[kind]
                return InstanceSet(stage, generator=gen, name=kind)
            if kind == "sphere_cap" and len(parts) == 1:
                return InstanceSet(stage, generator="sphere_cap", name=f"cap{float(parts[0]):g}",
                                   params={"max_polar_deg": float(parts[0])})
            if kind == "patch":
                mesh, xyz, radius = rest.rsplit(":", 2)
                point = [float(c) for c in xyz.split(",")]
                return InstanceSet(stage, generator="patch", name=f"{Path(mesh).stem}_{xyz}_r{float(radius):g}",
                                   params={"mesh": str(Path(mesh).resolve()), "point": point,
                                           "radius_mm": float(radius)})
        except (ValueError, IndexError):
            raise UserError(f"bad flatten instance {spec!r}; use {STAGES['flatten']}") from None
    p = Path(spec)
    if not p.is_file():
        raise UserError(f"{spec!r} is neither a file nor an instance spec of stage {stage}; use {STAGES[stage]}")
    params = {}
    if stage == "tsp" and getattr(args, "open", False):
        params["closed"] = False
    if stage == "orient":
        params["objective"] = getattr(args, "orient_objective", "robust")
    if stage == "pack" and p.suffix == ".json":
        params["metric"] = getattr(args, "pack_metric", "chebyshev")
    return InstanceSet(stage, files=(str(p.resolve()),), params=params)


def build_study(stage: str, args) -> Study:
    """The study of ``hybridfab bench STAGE`` (checked like a study file)."""
    from hybridfab.benchmarks.study.spec import parse_study
    from solvers import solvers_for

    if stage not in STAGES:
        raise UserError(f"unknown benchmark stage {stage!r}; known: {', '.join(STAGES)} (or give a study file)")
    specs = args.instances or default_instances(stage)
    if not specs:
        raise UserError(f"no instances: give --instances FILE... for stage {stage}")
    names = [s.strip() for s in args.solvers.split(",") if s.strip()] if args.solvers else \
        solvers_for(stage, available_only=True)
    if not names:
        raise UserError(f"no solvers for stage {stage}")
    if args.seeds < 1:
        raise UserError(f"--seeds must be at least 1, got {args.seeds}")
    budget = getattr(args, "budget", "time") or "time"
    work = getattr(args, "work_limit", None)
    header = StudyHeader(name=f"bench-{stage}", description=f"hybridfab bench {stage}", time_limit_s=float(args.time_limit),
                         threads=int(args.threads), seeds=tuple(range(args.seeds)), budget=budget)
    study = Study(header, {stage: StageSettings()}, tuple(instance_set(stage, s, args) for s in specs),
                  tuple(SolverEntry(stage, n, work_limit=work) for n in names))
    import hashlib
    import json
    from dataclasses import asdict

    data = asdict(study)
    data.pop("path", None)
    data.pop("sha256", None)
    data["stages"] = {}
    sha = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()
    return parse_study(data, "", sha)
