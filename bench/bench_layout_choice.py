"""The ``auto`` layout choice of the 100-part print-farm plate (``bench_plan.FARM``), alone: the
layouts are packed and the plate sliced once, then :func:`hybridfab.additive.plan._best_layout`
scores every (layout, strategy) pair in this process (``workers = 1``: the CPU time of every
task, one strategy and band height on one placement, or a layer-by-layer lower bound) and in the
fork pool of two (wall, and the CPU time of this process and of its workers); both tables must be
the same. The machine is shared: the CPU times are the estimate, the wall time of the pool is
inflated by the load.

    PYTHONPATH=$PWD python bench/bench_layout_choice.py [out_dir]
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _times() -> tuple[float, float]:
    t = os.times()
    return t.user + t.system, t.children_user + t.children_system


def main(out_dir: Path) -> None:
    import bench_plan as bp

    import hybridfab.additive.plan as plan_mod
    from hybridfab.additive.layout import plan_layouts
    from hybridfab.config.job import load_job

    cubes, b2, pawns = bp.FARM["100 parts"]
    with tempfile.TemporaryDirectory() as td:
        jp = Path(td) / "job.toml"
        jp.write_text(bp.FARM_JOB.format(root=bp.ROOT, cubes=cubes, b2=b2, pawns=pawns))
        job = load_job(jp)
    machine = job.load_machine()
    ms = plan_mod.move_settings(job.plan, job.slicing)
    layouts, unpacked = plan_layouts(job)
    plate = plan_mod.slice_layout(layouts[0], job.slicing, machine, per_spec=plan_mod.part_settings(job))

    tasks = []
    build = plan_mod._build_task

    def timed(i):
        c0 = time.process_time()
        out = build(i)
        _, task_list, *_ = plan_mod._SCORING
        key, name, dz, _ = task_list[i]
        tasks.append({"strategy": name, "band_height_mm": dz, "cpu_s": time.process_time() - c0})
        return out

    plan_mod._build_task = timed
    try:
        c0 = time.process_time()
        _, _, _, serial = plan_mod._best_layout(layouts, unpacked, plate, machine, job, ms, workers=1)
        serial_cpu = time.process_time() - c0
    finally:
        plan_mod._build_task = build
    p0, k0 = _times()
    t0 = time.perf_counter()
    _, _, _, pooled = plan_mod._best_layout(layouts, unpacked, plate, machine, job, ms, workers=2)
    wall = time.perf_counter() - t0
    p1, k1 = _times()
    same = json.dumps(serial, default=str) == json.dumps(pooled, default=str)
    out = {"serial_cpu_s": serial_cpu, "tasks": tasks, "pool_wall_s": wall, "pool_parent_cpu_s": p1 - p0,
           "pool_workers_cpu_s": k1 - k0, "same_table": same, "table": pooled}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "bench_layout_choice.json").write_text(json.dumps(out, indent=1, default=str))
    print(f"layout choice, 100 parts: serial {serial_cpu:.1f} s CPU; pool of 2: {wall:.1f} s wall, "
          f"{p1 - p0:.1f} s CPU here + {k1 - k0:.1f} s in the workers; same table: {same}")
    for t in sorted(tasks, key=lambda t: -t["cpu_s"]):
        dz = "" if t["band_height_mm"] is None else f" {t['band_height_mm']:g} mm"
        print(f"  {t['strategy']}{dz}: {t['cpu_s']:.2f} s CPU")
    for r in pooled:
        what = (f"{r['transitions']} moves, {r['total_time_s'] / 60:.2f} min" if "total_time_s" in r
                else r.get("not_built") or f"impossible: {r['infeasible'][:60]}")
        print(f"  {'*' if r['chosen'] else ' '} {r['layout']:<10} {str(r['strategy']):<28} {what}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/bench/layout_choice"))
