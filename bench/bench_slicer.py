"""Slicer benchmark: ours versus PrusaSlicer on every shipped model (/work/shared/data/models).

Also the organic test meshes (tests/data/organic) and, where prusa-slicer is installed, its own
sample scan (``BUNNY``, a decimated Stanford bunny) scaled to 50 mm. Same settings for both: 2 perimeters,
3 top / 3 bottom layers, 17 % infill, 0.2 mm layers, 0.4 mm width, automatic support material
at 45 deg from vertical, and one support setting for both slicers:

* default: PrusaSlicer's own support defaults (PrusaSlicer:
  ``--support-material --support-material-auto --support-material-threshold 45``, the rest at its
  defaults: XY gap 50 % of the external perimeter width, Z contact distance 0.2 mm, 3 interface
  layers counting the contact layer, 2.5 mm between the lines), given to ours through the
  ``[slicing]`` names a user would set: ``support_xy_gap_mm`` = half the external perimeter
  width (0.2 mm: the external perimeters are ``extrusion_width_mm`` wide),
  ``support_z_gap_mm = 0.2``, ``support_interface_layers = 3``, ``support_spacing_mm`` = 2.5 mm
  plus the bead spacing (PrusaSlicer's spacing is the gap between the lines, ours their pitch);
* ``--ps-same-support``: ours at the ``[slicing]`` defaults (XY gap 0.6 mm, Z gap 0.2 mm,
  2 interface layers, lines 2 mm apart), given to PrusaSlicer too (through
  :func:`hybridfab.additive.prusaslicer.support_options`).

Both settings are printed with the report. Per model: support filament (mm of filament under
``;TYPE:Support material*`` in each G-code), extrusion resting on nothing (the verifier's overhang
check run on both G-code files), total filament and slicing time, as ratios against the targets,
PASS/FAIL per row:

* unsupported: ours <= PrusaSlicer's + 10 %  (path length resting on nothing)
* support filament: ours <= 1.5 x PrusaSlicer's
* total filament: within +-10 % of PrusaSlicer's
* slicing time: ours <= 3 x PrusaSlicer's (PrusaSlicer: the whole executable run); also the
  CPU-time ratio (process_time for ours, user + sys of the prusa-slicer child), steadier than
  wall time on a loaded machine

Also the parser's speed on a synthetic 200k-line file. Without prusa-slicer only our columns
are printed. Run: ``PYTHONPATH=$PWD python bench/bench_slicer.py [OUT_DIR] [--ps-same-support]
[--only NAME[,NAME...]]`` (``--only``: the models whose file stem is one of the names, e.g.
``--only B7,pawn``) or ``python bench/run.py --only slicer``.
"""

from __future__ import annotations

import json
import resource
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path("/work/shared/data/models")
#: PrusaSlicer's sample shapes ship a decimated scan of the Stanford bunny (108 mm, 292 faces)
BUNNY = Path("/usr/share/PrusaSlicer/shapes/bunny.stl")
SCALED = {BUNNY: 50.0}           # largest extent, mm


def _model(name: str) -> Path | None:
    for base in (ROOT / "examples", ROOT / "tests" / "data" / "models", SHARED):
        if (base / name).is_file():
            return base / name
    return None


def _parser_speed() -> dict:
    from hybridfab.gcode.parser import parse_gcode

    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 200, (200_000, 2))
    e = rng.uniform(0, 1, 200_000)
    lines = ["G90", "M83"] + [f"G1 X{x:.3f} Y{y:.3f} E{d:.5f} F1800" for (x, y), d in zip(xy, e)]
    text = "\n".join(lines)
    t = time.perf_counter()
    p = parse_gcode(text)
    return {"lines": len(lines), "moves": len(p.moves), "parse_s": round(time.perf_counter() - t, 3)}


TARGETS = {"unsupported": "<= PS + 10 %", "support": "<= 1.5 x", "filament": "+-10 %", "time": "<= 3 x"}


def _judge(row: dict) -> None:
    """Ratios and PASS/FAIL per target (a target with nothing to compare says so)."""
    ok = []
    o, p = row["ours_unsupported_mm"], row["ps_unsupported_mm"]
    row["unsupported_ok"] = o <= p * 1.10 + 1e-6
    ok.append(row["unsupported_ok"])
    o, p = row["ours_support_mm"], row["ps_support_mm"]
    row["support_ratio"] = round(o / p, 3) if p > 0 else None
    row["support_ok"] = o <= 1.5 * p + 1e-6
    ok.append(row["support_ok"])
    row["filament_ratio"] = round(row["ours_filament_mm"] / row["ps_filament_mm"], 3)
    row["filament_ok"] = abs(row["filament_ratio"] - 1) <= 0.10
    ok.append(row["filament_ok"])
    row["time_ratio"] = round(row["ours_time_s"] / row["ps_time_s"], 2)
    row["time_ok"] = row["time_ratio"] <= 3.0
    ok.append(row["time_ok"])
    row["verdict"] = "PASS" if all(ok) else "FAIL"


def ps_default_support(settings):
    """``settings`` with PrusaSlicer 2.5's support defaults in our ``[slicing]`` names: XY gap
    50 % of the external perimeter width (ours is ``extrusion_width_mm``), contact distance 0.2 mm,
    3 interface layers (PrusaSlicer counts the contact layer among them, as ours does), lines
    2.5 mm apart (PrusaSlicer's spacing is the gap between the lines: our pitch is that plus the
    bead spacing)."""
    import dataclasses

    return dataclasses.replace(settings, support_xy_gap_mm=0.5 * settings.extrusion_width_mm,
                               support_z_gap_mm=0.2, support_interface_layers=3,
                               support_spacing_mm=round(2.5 + settings.spacing_mm, 4))


def _support_text(s) -> str:
    return (f"threshold {s.support_threshold_deg:g} deg, XY gap {s.support_xy_gap_mm:g} mm, "
            f"Z gap {s.support_z_gap_mm:g} mm, {s.support_interface_layers} interface layers, "
            f"line pitch {s.support_spacing_mm:g} mm (gap {s.support_spacing_mm - s.spacing_mm:.4g} mm)")


def main(out_dir: Path, *, ps_same: bool = False, only: list[str] | None = None) -> None:
    """Run the comparison (``ps_same``: PrusaSlicer given our ``[slicing]`` support defaults;
    otherwise ours given PrusaSlicer's; ``only``: the model stems to run)."""
    import trimesh

    from hybridfab.additive import prusaslicer
    from hybridfab.additive.slicing import slice_mesh
    from hybridfab.additive.slicing.part import place_centred
    from hybridfab.config.slicing import SliceSettings
    from hybridfab.gcode.overhang import check_overhangs
    from hybridfab.gcode.parser import parse_file, parse_gcode
    from hybridfab.gcode.writer import write_plate
    from hybridfab.machine import load_machine
    from hybridfab.toolpath import Plate

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    machine = load_machine("desktop")
    ex = machine.extrusion
    settings = SliceSettings(perimeters=2, top_layers=3, bottom_layers=3, infill_density=0.17,
                             layer_height_mm=0.2, first_layer_height_mm=0.2, extrusion_width_mm=0.4)
    if not ps_same:
        settings = ps_default_support(settings)
        mode = ("default: both at PrusaSlicer's support defaults; ours " + _support_text(settings)
                + "; PrusaSlicer --support-material-auto --support-material-threshold 45, the rest at its "
                "defaults (XY 50 % of the external perimeter width = "
                f"{0.5 * settings.extrusion_width_mm:g} mm, contact distance 0.2 mm, 3 interface layers, "
                "spacing 2.5 mm)")
    else:
        mode = ("--ps-same-support: both at our [slicing] support defaults; ours " + _support_text(settings)
                + "; PrusaSlicer " + " ".join(prusaslicer.support_options(settings)))
    print(mode, flush=True)
    has_ps = prusaslicer.available()
    if not has_ps:
        print("prusa-slicer not installed: only our columns (apt install prusa-slicer for the comparison)")
    models = sorted(SHARED.glob("*.stl")) if SHARED.is_dir() else []
    if not models:
        models = [p for p in (_model(n) for n in ("tower101.stl", "penholder.stl", "moai.stl")) if p]
    # smooth organic parts (no flat face: solid shells on slopes, internal bridges)
    models += sorted((ROOT / "tests" / "data" / "organic").glob("*.stl"))
    if BUNNY.is_file():
        models.append(BUNNY)
    if only:
        models = [m for m in models if m.stem in only]
        if not models:
            raise SystemExit(f"bench_slicer: no model named {', '.join(only)}")
    rows = []
    for path in models:
        name = path.name
        raw = trimesh.load(path)
        if path in SCALED:
            raw.apply_scale(SCALED[path] / max(raw.extents))
            name = f"{path.name} ({SCALED[path]:g} mm)"
        mesh = place_centred(raw, machine)
        t, c = time.perf_counter(), time.process_time()
        part = slice_mesh(mesh, settings, machine, name=path.stem)
        ours_s, ours_cpu = time.perf_counter() - t, time.process_time() - c
        ours = parse_gcode(write_plate(Plate(parts=[part], source="bench"), machine))
        oh = check_overhangs(ours, filament_mm=ex.filament_diameter_mm, nozzle_mm=ex.nozzle_diameter_mm)
        row = {"part": name, "faces": len(mesh.faces), "layers": len(part.layers),
               "ours_filament_mm": round(ours.total_extruded_mm, 1), "ours_time_s": round(ours_s, 2),
               "ours_cpu_s": round(ours_cpu, 2),
               "ours_support_mm": round(ours.support_filament_mm(), 1),
               "ours_unsupported_mm": round(oh.unsupported_mm, 1)}
        if has_ps:
            with tempfile.TemporaryDirectory() as tmp:
                stl = Path(tmp) / path.name
                mesh.export(stl)
                t, ru = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
                if not ps_same:
                    g = Path(tmp) / "ps.gcode"
                    subprocess.run([prusaslicer.BINARY, "--export-gcode", "--merge", "--dont-arrange",
                                    *prusaslicer.command_line(settings, machine), "--support-material",
                                    "--support-material-auto", "--support-material-threshold", "45",
                                    "--output", str(g), str(stl)], capture_output=True, check=True)
                else:
                    g = prusaslicer.run_prusaslicer([stl], settings, machine, Path(tmp) / "ps.gcode", supports=True)
                ps_s = time.perf_counter() - t
                ru2 = resource.getrusage(resource.RUSAGE_CHILDREN)
                ps_cpu = (ru2.ru_utime - ru.ru_utime) + (ru2.ru_stime - ru.ru_stime)   # user + sys
                ps = parse_file(g)
            poh = check_overhangs(ps, filament_mm=ex.filament_diameter_mm, nozzle_mm=ex.nozzle_diameter_mm)
            row.update(ps_filament_mm=round(ps.total_extruded_mm, 1), ps_time_s=round(ps_s, 2),
                       ps_cpu_s=round(ps_cpu, 2), cpu_ratio=round(ours_cpu / max(ps_cpu, 1e-9), 2),
                       ps_support_mm=round(ps.support_filament_mm(), 1),
                       ps_unsupported_mm=round(poh.unsupported_mm, 1))
            _judge(row)
        rows.append(row)
        print(json.dumps(row), flush=True)
    parser = _parser_speed()
    print(json.dumps({"parser": parser}))
    if rows and all(r["ours_support_mm"] == 0 for r in rows):
        print("note: our slicer wrote no support material on any model (no ;TYPE:Support material "
              "label): until supports land, the support and unsupported rows compare nothing against "
              "PrusaSlicer's supports")
    (out_dir / "bench_slicer.json").write_text(json.dumps({"targets": TARGETS, "mode": mode, "slicing": rows,
                                                           "parser": parser}, indent=1))
    md = [f"Support settings: {mode}\n\n"
          "| part | faces | support mm ours / PS (ratio, <= 1.5x) | unsupported mm ours / PS (<= PS + 10 %) | "
          "filament ratio (+-10 %) | time s ours / PS (ratio, <= 3x) | verdict |",
          "|---|---|---|---|---|---|---|"]
    for r in rows:
        if "ps_time_s" not in r:
            md.append(f"| {r['part']} | {r['faces']} | {r['ours_support_mm']} / - | {r['ours_unsupported_mm']} / - | "
                      f"- | {r['ours_time_s']} / - | - |")
            continue

        def flag(ok):
            return "ok" if ok else "FAIL"

        md.append(f"| {r['part']} | {r['faces']} | {r['ours_support_mm']} / {r['ps_support_mm']} "
                  f"({r['support_ratio'] if r['support_ratio'] is not None else '-'}, {flag(r['support_ok'])}) | "
                  f"{r['ours_unsupported_mm']} / {r['ps_unsupported_mm']} ({flag(r['unsupported_ok'])}) | "
                  f"{r['filament_ratio']} ({flag(r['filament_ok'])}) | {r['ours_time_s']} / {r['ps_time_s']} "
                  f"({r['time_ratio']}, {flag(r['time_ok'])}; CPU {r['ours_cpu_s']} / {r['ps_cpu_s']} = "
                  f"{r['cpu_ratio']}) | {r['verdict']} |")
    md.append(f"\nParser: {parser['lines']} lines in {parser['parse_s']} s.")
    text = "\n".join(md) + "\n"
    (out_dir / "bench_slicer.md").write_text(text)
    print(text)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="out/bench", help="output folder (default out/bench)")
    ap.add_argument("--ps-same-support", action="store_true",
                    help="PrusaSlicer given our [slicing] support defaults (default: ours given PrusaSlicer's)")
    ap.add_argument("--only", help="comma-separated model file stems (e.g. B7,pawn)")
    a = ap.parse_args()
    main(Path(a.out), ps_same=a.ps_same_support,
         only=[n.strip() for n in a.only.split(",") if n.strip()] if a.only else None)
