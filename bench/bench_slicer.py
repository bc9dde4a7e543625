"""Slicer benchmark: filament and slicing time, ours versus PrusaSlicer (when installed).

Parts: the 100 mm stepped tower, the pen holder and the Moai (~20k faces), with 2 perimeters,
3 top / 3 bottom layers, 17 % infill, 0.2 mm layers, 0.4 mm width. Also the parser's speed on a
synthetic 200k-line file. Run: ``PYTHONPATH=$PWD python bench/bench_slicer.py [OUT_DIR]``.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path("/work/shared/data/models")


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


def main(out_dir: Path) -> None:
    import trimesh

    from hybridfab.additive import prusaslicer
    from hybridfab.additive.slicing import slice_mesh
    from hybridfab.additive.slicing.part import place_centred
    from hybridfab.config.slicing import SliceSettings
    from hybridfab.machine import load_machine

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    machine = load_machine("desktop")
    settings = SliceSettings(perimeters=2, top_layers=3, bottom_layers=3, infill_density=0.17,
                             layer_height_mm=0.2, first_layer_height_mm=0.2, extrusion_width_mm=0.4)
    rows = []
    for name in ("tower101.stl", "penholder.stl", "moai.stl"):
        path = _model(name)
        if path is None:
            print(f"{name}: not found, skipped")
            continue
        mesh = place_centred(trimesh.load(path), machine)
        t = time.perf_counter()
        part = slice_mesh(mesh, settings, machine, name=path.stem)
        ours_s = time.perf_counter() - t
        row = {"part": name, "faces": len(mesh.faces), "layers": len(part.layers),
               "ours_filament_mm": round(part.extruded_mm, 1), "ours_time_s": round(ours_s, 2)}
        if prusaslicer.available():
            with tempfile.TemporaryDirectory() as tmp:
                stl = Path(tmp) / name
                mesh.export(stl)
                t = time.perf_counter()
                g = prusaslicer.run_prusaslicer([stl], settings, machine, Path(tmp) / "ps.gcode")
                ps_s = time.perf_counter() - t
                from hybridfab.gcode.parser import parse_file

                ps = parse_file(g)
            row.update(prusa_filament_mm=round(ps.total_extruded_mm, 1), prusa_time_s=round(ps_s, 2),
                       filament_ratio=round(part.extruded_mm / ps.total_extruded_mm, 3),
                       time_ratio=round(ours_s / ps_s, 2))
        rows.append(row)
        print(json.dumps(row))
    parser = _parser_speed()
    print(json.dumps({"parser": parser}))
    (out_dir / "bench_slicer.json").write_text(json.dumps({"slicing": rows, "parser": parser}, indent=1))
    md = ["| part | faces | layers | ours filament mm | PrusaSlicer mm | ratio | ours s | PrusaSlicer s | ratio |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['part']} | {r['faces']} | {r['layers']} | {r['ours_filament_mm']} | "
                  f"{r.get('prusa_filament_mm', '-')} | {r.get('filament_ratio', '-')} | {r['ours_time_s']} | "
                  f"{r.get('prusa_time_s', '-')} | {r.get('time_ratio', '-')} |")
    md.append(f"\nParser: {parser['lines']} lines in {parser['parse_s']} s.")
    (out_dir / "bench_slicer.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/bench"))
