"""Flattening benchmark: every flatten solver on the thesis' meshes and real scan patches.

Instances: wave 20 × 20 (400 v / 722 f, thesis Table 14), hemisphere 145 v / 264 f (Table 13),
wave 161 × 161 (51,200 f), and two patches cut from the Moai scan. Prints len / ang / area errors
(the frozen metrics of formulations.flatten.metrics), flips, boundary simplicity, scale and time,
with the thesis' and the SLIM-class anchors; writes flatten.json and flatten.md under out_dir.

    PYTHONPATH=$PWD /work/venv/bin/python bench/bench_flatten.py [out_dir]
"""

from __future__ import annotations

import json
import platform
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from formulations.flatten import FlattenProblem, distortion  # noqa: E402
from formulations.flatten import meshes as M  # noqa: E402
from solvers import SolveOptions, get_solver, is_available, solvers_for  # noqa: E402

MOAI = ROOT / "tests" / "data" / "flatten" / "moai.stl"

#: (len, ang, area) anchors: the thesis' EBF and ABF figures and SLIM-class numbers
ANCHORS = {
    "wave20": {"thesis EBF": (0.020367, 0.037288, 0.030595), "thesis ABF": (0.028007, 0.03127, 0.065139),
               "SLIM-class": (0.0162, 0.0147, 0.0247)},
    "hemisphere": {"thesis EBF": (0.0885, 0.11365, 0.049692), "thesis ABF": (0.13159, 0.10302, 0.097674),
                   "SLIM-class": (0.115, 0.061, 0.168), "target": (0.121, 0.065, 0.177)},
}


def _moai_patch(direction, radius_mm):
    import trimesh

    mesh = trimesh.load(MOAI)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    center = v[np.argmin(np.linalg.norm(v - np.asarray(direction, float), axis=1))]
    return M.cut_patch(v, f, center, radius_mm)


def instances():
    yield "wave20", M.wave(20), 60.0
    yield "hemisphere", M.hemisphere(), 60.0
    yield "wave161", M.wave(161), 120.0
    yield "moai_front_r10", _moai_patch((0, 17, 45), 10.0), 30.0
    yield "moai_side_r18", _moai_patch((16, 0, 45), 18.0), 30.0


def run_one(problem, solver, time_limit_s):
    res = get_solver("flatten", solver).solve(problem, SolveOptions(time_limit_s=time_limit_s, seed=0))
    row = {"solver": solver, "status": res.status.value, "stop_reason": res.stop_reason,
           "wall_time_s": round(res.wall_time_s, 3), "objective": res.objective}
    if res.solution is not None:
        d = distortion(problem.vertices, problem.faces, res.solution)
        row.update({k: (round(v, 6) if isinstance(v, float) else v) for k, v in d.items()})
    for k in ("iterations", "init", "return_status", "returned_start", "flips_after_averaging"):
        if k in res.extra:
            row[k] = res.extra[k]
    return row


def main(out_dir: Path) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    import casadi
    import scipy

    header = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
              "casadi": casadi.__version__, "machine": platform.machine()}
    rows = []
    md = ["# flatten benchmark", "", f"versions: {header}", "",
          "| instance | V/F | solver | status | len_err | ang_err | area_err | flips | simple | scale | time s |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, (v, f), limit in instances():
        p = FlattenProblem(v, f, name=name)
        for solver in solvers_for("flatten"):
            if not is_available("flatten", solver):
                continue
            lim = limit if solver != "spring" or p.n < 5000 else 20.0
            row = {"instance": name, "n_vertices": p.n, "n_faces": p.n_faces, **run_one(p, solver, lim)}
            rows.append(row)
            line = (f"| {name} | {p.n}/{p.n_faces} | {solver} | {row['status']} | {row.get('len_err', '-')} | "
                    f"{row.get('ang_err', '-')} | {row.get('area_err', '-')} | {row.get('flips', '-')} | "
                    f"{row.get('boundary_simple', '-')} | {row.get('scale', '-')} | {row['wall_time_s']} |")
            md.append(line)
            print(line, flush=True)
        for label, (a, b, c) in ANCHORS.get(name, {}).items():
            md.append(f"| {name} | anchor | {label} | | {a} | {b} | {c} | | | | |")
    (out_dir / "flatten.json").write_text(json.dumps({"header": header, "rows": rows}, indent=1))
    (out_dir / "flatten.md").write_text("\n".join(md) + "\n")
    print(f"wrote {out_dir / 'flatten.json'} and {out_dir / 'flatten.md'}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "out" / "bench")
