"""Print-plan benchmark: inter-part transitions, their time and the total time with cooling,
layer-by-layer vs band vs sequential, on plates of 2, 5, 6 and 16 parts up to 100 mm tall on the
desktop bed (250 x 210 mm; the gantry a 40 mm band in Y from 20 mm above the tip: parts taller
than that print one by one when they can stand apart along Y, placed with the print order by
the sequential pack stage); our slicing, and ``resequence`` of PrusaSlicer's layer-by-layer
G-code of the same placed parts where ``prusa-slicer`` is installed.

Transition time is counted move by move with the ``stop`` model (rest-to-rest trapezoids at the
desktop's 150 mm/s travel and 1500 mm/s² in XY, 12 mm/s in Z), as the planner counts it.

The one-by-one pack stage (positions and print order together, ``sequential/cpsat``) also runs
on every plate by itself, whatever the strategy stage's pre-check says: its status (a proven
infeasibility names the parts and the head box), path, bound, wall and CPU time.


Print-farm scale (``FARM``): 100 parts (40 cubes of 20 mm, 30 B2, 30 pawns, oriented by
``auto``) and a 30-part plate of the same mix on ``hybrid-gantry`` (1.5 x 1.8 m), ``strategy =
"auto"`` choosing layout and strategy together. Per plate: planning wall and CPU time (this
process and its slicing workers), the verifier's share (parse + checks), the chosen plan's
inter-part moves and total time against layer by layer on its own tight layout (">=": auto
did not build that schedule, its proven lower bounds exceed the best total; the bounds stand
in, so a target met against them is met against the real schedule), and the target's verdict:
at most a tenth of the layer-by-layer moves, total no longer, planning <= 60 s. The machine is shared: the wall time is inflated by the load, the CPU time is the
estimate of the unloaded wall time, except where a stage runs in two processes at once (the
slicing, the scoring of the candidate layouts and the verifier's overhang check: there the
CPU time adds both processes and the unloaded wall is shorter). The pack stage's time limit is
set to 5 s: the budget all the layouts' packings share (the default is 30 s).

    PYTHONPATH=$PWD python bench/bench_plan.py [out_dir] [--no-prusa] [--farm-only | --no-farm]
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples" / "plan"

PLATES = {
    "2 towers": """machine = "desktop"
[[parts]]
mesh = "{ex}/tower101.stl"
copies = 2
orient = "keep"
[layout]
solver = ["cpsat", "decomp"]
time_limit_s = 5
[slicing]
layer_height_mm = 0.25
first_layer_height_mm = 0.25
""",
    "5 parts": (EX / "five_parts.toml").read_text().replace('mesh = "', 'mesh = "{ex}/'),
    # short parts beside the tall ones: a single Y column of all six would need 258 mm of depth
    "2 towers + 4 B2": """machine = "desktop"
[[parts]]
mesh = "{ex}/tower101.stl"
copies = 2
orient = "keep"
[[parts]]
mesh = "{ex}/B2.stl"
copies = 4
orient = "keep"
[layout]
time_limit_s = 10
[slicing]
layer_height_mm = 0.25
first_layer_height_mm = 0.25
""",
    "16 parts": """machine = "desktop"
[[parts]]
mesh = "{ex}/tower101.stl"
orient = "keep"
scale = 0.4
copies = 6
[[parts]]
mesh = "{ex}/B2.stl"
orient = "keep"
copies = 5
[[parts]]
mesh = "{ex}/pawn.stl"
orient = "keep"
copies = 5
[layout]
solver = ["decomp", "ga"]
time_limit_s = 10
spacing_mm = 3
[slicing]
layer_height_mm = 0.25
first_layer_height_mm = 0.25
""",
}

FARM = {
    "100 parts": (40, 30, 30),
    "30 parts": (12, 9, 9),
}
FARM_JOB = """machine = "hybrid-gantry"
[[parts]]
mesh = "{root}/tests/data/layout/xyzcube20.stl"
copies = {cubes}
[[parts]]
mesh = "{root}/examples/plan/B2.stl"
copies = {b2}
[[parts]]
mesh = "{root}/examples/plan/pawn.stl"
copies = {pawns}
[layout]
time_limit_s = 5
[plan]
strategy = "auto"
"""
TARGET_S = 60.0

PRUSA = ["--export-gcode", "--gcode-label-objects", "--layer-height", "0.25", "--first-layer-height", "0.25",
         "--perimeters", "2", "--top-solid-layers", "3", "--bottom-solid-layers", "3", "--fill-density", "17%",
         "--travel-speed", "150", "--bed-shape", "0x0,250x0,250x210,0x210", "--dont-arrange",
         "--skirts", "0"]


def _row(plate: str, source: str, data: dict, plan_s: float) -> list[dict]:
    rows = []
    for label, v in data["comparison"].items():
        if "infeasible" in v:
            rows.append({"plate": plate, "source": source, "strategy": label, "infeasible": v["infeasible"]})
            continue
        if "not_built" in v:
            rows.append({"plate": plate, "source": source, "strategy": label, "not_built": v["not_built"]})
            continue
        rows.append({"plate": plate, "source": source, "strategy": label, "transitions": v["transitions"],
                     "transition_s": v["transition_s"], "print_s": v["print_s"], "cooling_s": v["cooling_s"],
                     "total_s": v["total_s"], "chosen": label == data["strategy"]["label"]})
    rows.append({"plate": plate, "source": source, "strategy": "(plan)", "verified": data["verdict"]["ok"],
                 "planning_s": plan_s, "chosen_label": data["strategy"]["label"]})
    return rows


def _sequential_stage(plate: str, job) -> dict:
    """The sequential pack stage on the plate's parts, run directly (CP-SAT, the job's time limit)."""
    from hybridfab.additive.layout import _prepare, sequential_problem
    from hybridfab.driver import Driver
    from solvers import SolveOptions, get_solver

    machine, prepared, inst, names, sizes, _ = _prepare(job, lambda *a, **k: None, Driver.for_job(job))
    heights = [prepared[i].height_mm for i, _ in inst]
    sp = sequential_problem(job, machine, sizes, heights, names)
    t0 = time.process_time()
    r = get_solver("sequential", "cpsat").solve(sp, SolveOptions(time_limit_s=job.layout.time_limit_s))
    return {"plate": plate, "source": "ours", "strategy": "(sequential pack)", "solver": "cpsat",
            "status": r.status.value, "stop_reason": r.stop_reason, "objective_mm": r.objective,
            "bound_mm": r.bound, "gap": r.gap, "wall_s": r.wall_time_s, "cpu_s": time.process_time() - t0,
            "order": None if r.solution is None else list(r.solution.order), "core": r.extra.get("core"),
            "boxes": r.extra.get("boxes"), "why": r.log.splitlines()[0] if r.log else "", "n": len(inst)}


def farm_rows(out_dir: Path) -> list[dict]:
    """The print-farm plates (module doc): one row each."""
    from hybridfab.additive.plan import cpu_time, run_plan
    from hybridfab.config.job import load_job

    rows = []
    for name, (cubes, b2, pawns) in FARM.items():
        with tempfile.TemporaryDirectory() as td:
            jp = Path(td) / "job.toml"
            jp.write_text(FARM_JOB.format(root=ROOT, cubes=cubes, b2=b2, pawns=pawns))
            job = load_job(jp)
            t0, c0 = time.perf_counter(), cpu_time()
            data = run_plan(job, out_dir / name.replace(" ", "_"), quiet=True, report=None)
            wall, cpu = time.perf_counter() - t0, cpu_time() - c0
        table = data["auto_table"]
        layer = [r for r in table if r["layout"] == "layer" and r["strategy"] == "layer"
                 and ("transitions" in r or "not_built" in r)]
        ref = layer[0] if layer else None
        if ref is not None and "not_built" in ref:
            # auto skipped it (its proven lower bound exceeds the best total): the bounds stand
            # for it, and the targets checked against them hold against its real numbers too
            ref = {"transitions": ref["transitions_lower_bound"], "total_time_s": ref["lower_bound_s"],
                   "bound": True}
        st, sc = data["stage_time_s"], data["stage_cpu_s"]
        row = {"plate": name, "parts": cubes + b2 + pawns, "machine": "hybrid-gantry", "chosen": data["strategy"]["label"],
               "layout": data["layout"]["strategy"]["name"], "transitions": data["transitions"],
               "total_s": data["total_time_s"], "verified": data["verdict"]["ok"],
               "planning_wall_s": wall, "planning_cpu_s": cpu,
               "verifier_wall_s": st.get("parse", 0.0) + st.get("verify", 0.0),
               "verifier_cpu_s": sc.get("parse", 0.0) + sc.get("verify", 0.0),
               "stage_time_s": st, "stage_cpu_s": sc}
        if ref is not None:
            row.update(layer_transitions=ref["transitions"], layer_total_s=ref["total_time_s"],
                       layer_is_bound=ref.get("bound", False),
                       moves_ok=data["transitions"] <= ref["transitions"] / 10,
                       total_ok=data["total_time_s"] <= ref["total_time_s"] + 1e-6)
        row["time_ok_cpu"] = cpu <= TARGET_S
        rows.append(row)
    return rows


def farm_table(rows: list[dict]) -> str:
    lines = ["| plate | chosen (layout) | inter-part moves (layer by layer) | total h (layer by layer) | "
             "planning wall / CPU s | verifier wall / CPU s | verified | target: moves <= 1/10, total <= layer, "
             f"CPU <= {TARGET_S:g} s |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        yes = {True: "yes", False: "NO", None: "-"}
        lines.append(
            f"| {r['plate']} | {r['chosen']} ({r['layout']}) | {r['transitions']} "
            f"({'>= ' if r.get('layer_is_bound') else ''}{r.get('layer_transitions', '-')}) | "
            f"{r['total_s'] / 3600:.2f} ({'>= ' if r.get('layer_is_bound') else ''}"
            f"{r.get('layer_total_s', float('nan')) / 3600:.2f}) | "
            f"{r['planning_wall_s']:.1f} / {r['planning_cpu_s']:.1f} | {r['verifier_wall_s']:.1f} / "
            f"{r['verifier_cpu_s']:.1f} | {'OK' if r['verified'] else 'FAILED'} | "
            f"{yes[r.get('moves_ok')]}, {yes[r.get('total_ok')]}, {yes[r['time_ok_cpu']]} |")
    stages = "\n".join(f"- {r['plate']}: " + ", ".join(f"{k} {r['stage_time_s'][k]:.1f}/{r['stage_cpu_s'].get(k, 0):.1f}"
                                                      for k in r["stage_time_s"]) for r in rows)
    return "\n".join(lines) + "\n\nstage wall/CPU s:\n" + stages


def main(out_dir: Path, use_prusa: bool = True, farm: str = "yes") -> None:
    from hybridfab.additive.layout import plan_layout, write_plate
    from hybridfab.additive.plan import run_plan, run_resequence
    from hybridfab.config.job import load_job
    from hybridfab.config.plan import PlanSettings
    from hybridfab.machine import load_machine
    from hybridfab.report.plan_report import write_report

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if farm != "no":
        frows = farm_rows(out_dir / "farm")
        (out_dir / "bench_plan_farm.json").write_text(json.dumps(frows, indent=1))
        md = farm_table(frows)
        (out_dir / "bench_plan_farm.md").write_text(md + "\n")
        print(md)
        if farm == "only":
            return
    rows: list[dict] = []
    machine = load_machine("desktop")
    prusa = shutil.which("prusa-slicer") if use_prusa else None
    for name, text in PLATES.items():
        tag = name.replace(" ", "_")
        with tempfile.TemporaryDirectory() as td:
            jp = Path(td) / "job.toml"
            jp.write_text(text.format(ex=EX))
            job = load_job(jp)
            rows.append(_sequential_stage(name, job))
            t0 = time.perf_counter()
            data = run_plan(job, out_dir / tag / "ours", compare=True, quiet=True, report=write_report)
            plan_s = time.perf_counter() - t0
            rows += _row(name, "ours", data, plan_s)
            seq = data["comparison"].get("sequential", {})
            # auto packs one layout per strategy: one by one may be feasible on its own layout only
            own = [r for r in data.get("auto_table", []) if r.get("layout") == "sequential"
                   and r.get("strategy") == "sequential" and "transitions" in r]
            if own and "transitions" not in seq:
                rows.append({"plate": name, "source": "ours", "strategy": "sequential (its own layout)",
                             "transitions": own[0]["transitions"], "total_s": own[0]["total_time_s"],
                             "own_layout": True})
            if ("transitions" in seq or own) and data["strategy"]["label"] != "sequential":
                # one by one is feasible but not the fastest: plan and verify it too
                t0 = time.perf_counter()
                sj = dataclasses.replace(job, plan=dataclasses.replace(job.plan, strategy="sequential"),
                                         layout=dataclasses.replace(job.layout, strategy="sequential"))
                d_seq = run_plan(sj, out_dir / tag / "ours_sequential", quiet=True, report=None)
                rows.append({"plate": name, "source": "ours", "strategy": "(plan)",
                             "verified": d_seq["verdict"]["ok"], "planning_s": time.perf_counter() - t0,
                             "chosen_label": d_seq["strategy"]["label"] + " (requested)",
                             "plan_transitions": d_seq["transitions"]})
            if prusa:
                layout = plan_layout(job)
                p3, _ = write_plate(layout, Path(td))
                g = Path(td) / "prusa.gcode"
                t0 = time.perf_counter()
                r = subprocess.run([prusa, *PRUSA, "--output", str(g), str(p3)], capture_output=True, text=True)
                prusa_s = time.perf_counter() - t0
                if r.returncode != 0 or not g.is_file():
                    rows.append({"plate": name, "source": "prusaslicer", "error": (r.stderr or r.stdout)[-300:]})
                    continue
                t0 = time.perf_counter()
                d2 = run_resequence(g, machine, out_dir / tag / "prusa", strategy="auto", compare=True, quiet=True,
                                    plan=PlanSettings(estimate=False), report=write_report)
                rows += _row(name, "resequence(prusaslicer)", d2, time.perf_counter() - t0)
                rows.append({"plate": name, "source": "prusaslicer", "strategy": "(slicing)", "prusa_slicing_s": prusa_s})
    layer = {(r["plate"], r["source"]): r for r in rows if r.get("strategy") == "layer" and "transitions" in r}
    for r in rows:
        ref = layer.get((r["plate"], r.get("source")))
        if "transitions" in r and not r.get("own_layout") and ref is not None and ref["transitions"]:
            r["transitions_vs_layer"] = r["transitions"] / ref["transitions"] - 1.0
            r["transition_s_vs_layer"] = r["transition_s"] / ref["transition_s"] - 1.0
            r["total_vs_layer"] = r["total_s"] / ref["total_s"] - 1.0
    (out_dir / "bench_plan.json").write_text(json.dumps(rows, indent=1))
    lines = ["| plate | source | strategy | transitions | transition (min) | printing (min) | cooling (min) | "
             "total (min) | vs layer: transitions / transition time / total |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r.get("own_layout"):
            lines.append(f"| {r['plate']} | ours | {r['strategy']} | {r['transitions']} | | | | "
                         f"{r['total_s'] / 60:.2f} | |")
            continue
        if "transitions" in r:
            vs = (f"{100 * r['transitions_vs_layer']:+.1f} % / {100 * r['transition_s_vs_layer']:+.1f} % / "
                  f"{100 * r['total_vs_layer']:+.2f} %") if "total_vs_layer" in r else ""
            lines.append(f"| {r['plate']} | {r['source']} | {r['strategy']}{' *' if r['chosen'] else ''} | "
                         f"{r['transitions']} | {r['transition_s'] / 60:.3f} | {r['print_s'] / 60:.2f} | "
                         f"{r['cooling_s'] / 60:.2f} | {r['total_s'] / 60:.2f} | {vs} |")
        elif "infeasible" in r:
            lines.append(f"| {r['plate']} | {r['source']} | {r['strategy']} | impossible: {r['infeasible'][:160]} |||||| ")
        elif "not_built" in r:
            lines.append(f"| {r['plate']} | {r['source']} | {r['strategy']} | {r['not_built']} |||||| ")
        elif "planning_s" in r:
            lines.append(f"| {r['plate']} | {r['source']} | plan: {r['chosen_label']}, verified "
                         f"{'OK' if r['verified'] else 'FAILED'}, planning {r['planning_s']:.1f} s |||||||")
        elif r.get("strategy") == "(sequential pack)":
            num = (f"path {r['objective_mm']:.1f} mm, bound {r['bound_mm']:.1f} mm, order {r['order']}"
                   if r["objective_mm"] is not None else r["why"][:200])
            lines.append(f"| {r['plate']} | sequential pack stage (cpsat) | {r['status']} ({r['stop_reason']}) | "
                         f"{num}; {r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU |||||| ")
        elif "prusa_slicing_s" in r:
            lines.append(f"| {r['plate']} | prusaslicer | slicing {r['prusa_slicing_s']:.1f} s |||||||")
        else:
            lines.append(f"| {r['plate']} | {r.get('source')} | error {r.get('error', '')[:80]} |||||||")
    lines += ["", "Target: a plate whose parts can be separated along Y prints one by one with n - 1 transitions "
                  "and zero violations."]
    for plate in PLATES:
        st = next((r for r in rows if r["plate"] == plate and r.get("strategy") == "(sequential pack)"), None)
        seq = next((r for r in rows if r["plate"] == plate and r.get("source") == "ours"
                    and str(r.get("strategy", "")).startswith("sequential") and "transitions" in r), None)
        ver = [r for r in rows if r["plate"] == plate and r.get("source") == "ours" and "verified" in r
               and str(r.get("chosen_label", "")).startswith("sequential")]
        if st is None:
            continue
        if seq is not None and "transitions" in seq:
            ok = (seq["transitions"] == st["n"] - 1 and bool(ver) and all(r["verified"] for r in ver)
                  and all(r.get("plan_transitions", st["n"] - 1) == st["n"] - 1 for r in ver))
            lines.append(f"- {plate}: one by one, {seq['transitions']} transitions for {st['n']} parts, verifier "
                         f"{'OK' if ver and all(r['verified'] for r in ver) else 'not run or FAILED'}: "
                         f"{'met' if ok else 'NOT met'}")
        else:
            lines.append(f"- {plate}: not one by one; the sequential pack stage says {st['status']} "
                         f"({st['stop_reason']}){': ' + st['why'][:400] if st['status'] == 'infeasible' else ''}")
    md = "\n".join(lines)
    (out_dir / "bench_plan.md").write_text(md + "\n")
    print(md)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    main(Path(args[0]) if args else ROOT / "out" / "bench" / "plan", use_prusa="--no-prusa" not in sys.argv,
         farm="only" if "--farm-only" in sys.argv else "no" if "--no-farm" in sys.argv else "yes")
