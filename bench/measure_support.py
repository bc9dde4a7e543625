"""Support / gap-fill / speed measurements: the built-in slicer against PrusaSlicer 2.5.

Per model: filament (total and support), slicing wall time, and the unsupported extrusion (a
point of layer k further than w/2 + h*tan(threshold) from every extrusion of layer k-1, support
included), counted on perimeters, bottom surfaces and gap fill (not on
infill, support or bridges). Both slicers get 2 perimeters, 3 top / 3 bottom layers,
17 % infill, 0.2 mm layers; PrusaSlicer runs with automatic support and our support settings
(:func:`hybridfab.additive.prusaslicer.support_options`).
Run: ``PYTHONPATH=$PWD python bench/measure_support.py [model.stl | blob ...] [--set key=value ...]``
(``--set`` changes our settings only, e.g. ``support_xy_gap_mm=0.2`` as PrusaSlicer's default).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SHARED = Path("/work/shared/data/models")
MODELS = ["tower101.stl", "penholder.stl", "moai.stl", "pawn.stl", "B2.stl", "B0.stl", "B5.stl", "B7.stl",
          "cup1.stl", "xyzcube20.stl"]


def blob_mesh():
    """An organic test mesh: a lumpy mushroom (a deformed sphere with a narrow foot, flat bottom)."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    v = m.vertices.copy()
    th, ph = np.arctan2(v[:, 1], v[:, 0]), np.arccos(np.clip(v[:, 2], -1, 1))
    r = 12 * (1 + 0.12 * np.sin(3 * th) * np.sin(2 * ph) + 0.08 * np.cos(5 * ph))
    foot = 0.35 + 0.65 / (1 + np.exp(-(v[:, 2] + 0.1) * 8))        # narrow below the equator
    v = v * np.c_[r * foot, r * foot, r * 0.9]
    m = trimesh.Trimesh(v, m.faces, process=True)
    m = m.slice_plane((0, 0, -9), (0, 0, 1), cap=True)
    m.apply_translation((0, 0, -m.bounds[0][2]))
    return m


def unsupported_mm(part, threshold_deg: float = 45.0, step_mm: float = 0.5) -> float:
    """Length of extrusion further than w/2 + h*tan(threshold) from the layer below's extrusion."""
    import shapely

    from hybridfab.toolpath.features import Feature

    checked = {Feature.EXTERNAL_PERIMETER, Feature.PERIMETER, Feature.OVERHANG_PERIMETER, Feature.BOTTOM,
               Feature.GAP_FILL}
    total = 0.0
    prev = None
    for lay in part.layers:
        paths = [p for p in lay.paths() if not p.is_travel and p.extruded_mm > 0]
        if prev is not None and paths:
            lim = 0.2 + lay.height_mm * math.tan(math.radians(threshold_deg))
            for p in paths:
                if p.feature not in checked:
                    continue
                ln = shapely.LineString(p.xyz[:, :2])
                n = max(2, int(ln.length / step_mm) + 1)
                pts = shapely.line_interpolate_point(ln, np.linspace(0, ln.length, n))
                far = ~shapely.dwithin(prev, pts, lim)
                total += far.sum() * ln.length / n
        lines = [shapely.LineString(p.xyz[:, :2]) for p in paths if len(p.xyz) >= 2]
        if lines:
            prev = shapely.MultiLineString(lines)
            shapely.prepare(prev)
        if lay.index == 0 and not lines:
            prev = None
    return total


def main(names: list[str], overrides: list[str]) -> None:
    import trimesh

    from hybridfab.additive import prusaslicer
    from hybridfab.additive.gcode_import import import_gcode
    from hybridfab.additive.slicing import slice_mesh
    from hybridfab.additive.slicing.part import place_centred
    from hybridfab.config.slicing import SliceSettings, apply_overrides
    from hybridfab.machine import load_machine
    from hybridfab.toolpath.features import Feature

    machine = load_machine("desktop")
    s = SliceSettings(perimeters=2, top_layers=3, bottom_layers=3, infill_density=0.17,
                      layer_height_mm=0.2, first_layer_height_mm=0.2, extrusion_width_mm=0.4)
    ours = apply_overrides(s, overrides)
    sup = {Feature.SUPPORT, Feature.SUPPORT_INTERFACE}
    for name in names or MODELS + ["blob"]:
        mesh = blob_mesh() if name == "blob" else trimesh.load(Path(name) if "/" in name else SHARED / name)
        mesh = place_centred(mesh, machine)
        t = time.perf_counter()
        part = slice_mesh(mesh, ours, machine, name=Path(name).stem)
        ours_s = time.perf_counter() - t
        f = part.extruded_by_feature()
        row = {"part": Path(name).name, "ours_mm": round(part.extruded_mm, 1),
               "ours_support_mm": round(sum(v for k, v in f.items() if k in sup), 1),
               "ours_gap_fill_mm": round(f.get(Feature.GAP_FILL, 0.0), 1),
               "ours_bridge_mm": round(f.get(Feature.BRIDGE_INFILL, 0.0), 1),
               "ours_s": round(ours_s, 2), "ours_unsupported_mm": round(unsupported_mm(part), 1)}
        if prusaslicer.available():
            with tempfile.TemporaryDirectory() as tmp:
                stl = Path(tmp) / "m.stl"
                mesh.export(stl)
                out = Path(tmp) / "ps.gcode"
                cmd = ["prusa-slicer", "--export-gcode", "--merge", "--dont-arrange",
                       *prusaslicer.command_line(s, machine, supports=True),
                       "--output", str(out), str(stl)]
                t = time.perf_counter()
                subprocess.run(cmd, capture_output=True, check=True)
                ps_s = time.perf_counter() - t
                ps = import_gcode(out).parts[0]
            g = ps.extruded_by_feature()
            row.update(ps_mm=round(ps.extruded_mm, 1),
                       ps_support_mm=round(sum(v for k, v in g.items() if k in sup), 1),
                       ps_s=round(ps_s, 2), ps_unsupported_mm=round(unsupported_mm(ps), 1),
                       filament_ratio=round(part.extruded_mm / ps.extruded_mm, 3),
                       time_ratio=round(ours_s / ps_s, 2))
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    sets = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--set"]
    main([a for i, a in enumerate(args) if a != "--set" and (i == 0 or args[i - 1] != "--set")], sets)
