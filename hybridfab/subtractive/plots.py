"""The carving report: report.html (an offline plotly 3D view, plotly.js inlined) and PNGs
drawn with matplotlib -- the 2D paths (carve blue, transitions red, as thesis Fig. 5.2-6), the
flattened patch with the logo on it, and the part's patch with the path. Imported lazily."""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np


def _paths_png(out, path: Path) -> None:
    import matplotlib.pyplot as plt

    polys = out.ordered.polylines
    fig, ax = plt.subplots(figsize=(6, 6))
    for i, p in enumerate(polys):
        ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=1.0, label="carve" if i == 0 else None)
        if i + 1 < len(polys):
            q = polys[i + 1][0]
            ax.plot([p[-1, 0], q[0]], [p[-1, 1], q[1]], color="tab:red", lw=0.8, ls="--",
                    label="transition" if i == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("u (mm)")
    ax.set_ylabel("v (mm)")
    ax.set_title(f"2D paths: {len(polys)} polylines, carve {out.ordered.carve_mm:.1f} mm, "
                 f"pen-up {out.ordered.penup_mm:.1f} mm", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _flattened_png(out, path: Path) -> None:
    import matplotlib.pyplot as plt

    from hybridfab.subtractive.projection import flattened_placement

    patch = out.patch
    angle = out.summary["job"]["angle_deg"]
    pl = flattened_placement(patch, angle)
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.triplot(patch.uv[:, 0], patch.uv[:, 1], patch.faces, color="0.8", lw=0.3)
    for p in out.ordered.polylines:
        q = pl.to_plane(p)
        ax.plot(q[:, 0], q[:, 1], color="tab:blue", lw=1.0)
    ax.plot(*pl.origin, "k+", ms=10)
    ax.set_aspect("equal")
    ax.set_title(f"flattened patch ({patch.flatten['result']['solver']}) with the logo", fontsize=9)
    ax.set_xlabel("mm")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _part_png(out, path: Path) -> None:
    import matplotlib.pyplot as plt

    patch = out.patch
    tp = out.toolpath
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    v = patch.vertices
    ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=patch.faces, color="0.85", alpha=0.5, lw=0)
    pts = np.where(tp.carve[:, None], tp.part, np.nan)
    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color="tab:blue", lw=1.0)
    air = np.where(~tp.carve[:, None], tp.part, np.nan)
    ax.plot(air[:, 0], air[:, 1], air[:, 2], color="tab:red", lw=0.5)
    lo, hi = v.min(axis=0), v.max(axis=0)
    c, r = (lo + hi) / 2, float(np.max(hi - lo)) / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_title("part (reachable patch) with the carving path", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plotly_3d(out) -> str:
    import plotly.graph_objects as go

    patch = out.patch
    tp = out.toolpath
    v, f = patch.vertices, patch.faces
    carve = np.where(tp.carve[:, None], tp.part, np.nan)
    air = np.where(~tp.carve[:, None], tp.part, np.nan)
    fig = go.Figure([
        go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2], color="lightgray",
                  opacity=0.6, name="patch"),
        go.Scatter3d(x=carve[:, 0], y=carve[:, 1], z=carve[:, 2], mode="lines",
                     line={"color": "blue", "width": 3}, name="carve"),
        go.Scatter3d(x=air[:, 0], y=air[:, 1], z=air[:, 2], mode="lines",
                     line={"color": "red", "width": 1}, name="transition"),
    ])
    fig.update_layout(scene={"aspectmode": "data"}, height=650, margin={"l": 0, "r": 0, "t": 30, "b": 0},
                      title="part with the carving path (drag to rotate)")
    return fig.to_html(full_html=False, include_plotlyjs=True)


def write_report(out, out_dir: Path) -> dict:
    """Write the PNGs and report.html into ``out_dir``; returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    pngs = {"paths_png": "paths.png", "flattened_png": "flattened.png", "part_png": "part.png"}
    _paths_png(out, out_dir / pngs["paths_png"])
    _flattened_png(out, out_dir / pngs["flattened_png"])
    _part_png(out, out_dir / pngs["part_png"])
    s = out.summary
    rows = []
    for m, d in s["projection_metrics"].items():
        if "error" in d:
            rows.append(f"<tr><td>{m}</td><td colspan=5>{html.escape(d['error'])}</td></tr>")
        else:
            rows.append(f"<tr><td>{m}</td><td>{d['spacing_mm']:g}</td><td>{d['mean_abs_error_mm']:.3g}</td>"
                        f"<td>{d['max_abs_error_mm']:.3g}</td><td>{d['mean_rel_error']:.3g}</td>"
                        f"<td>{d['total_rel_error']:.3g}</td></tr>")
    facts = {k: s[k] for k in ("point_count", "carve_length_mm", "penup_length_mm",
                               "penup_nearest_neighbour_mm", "lifts", "order_solver", "projection")}
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>hybridfab carve report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} td,th{{padding:2px 8px;border-bottom:1px solid #ddd}}
img{{max-width:48%;}}</style></head><body>
<h1>Carving: {html.escape(Path(s['image']).name)} on {html.escape(Path(s['mesh']).name)}</h1>
<pre>{html.escape(json.dumps(facts, indent=1))}</pre>
<h2>Projection length error (thesis eq. 5-4)</h2>
<table><tr><th>method</th><th>spacing mm</th><th>mean |l2d-l3d| mm</th><th>max mm</th>
<th>mean relative</th><th>total relative</th></tr>{''.join(rows)}</table>
<h2>2D paths and the flattened patch</h2>
<img src="{pngs['paths_png']}" alt="2D paths: carve blue, transitions red">
<img src="{pngs['flattened_png']}" alt="flattened patch with the logo">
<h2>Part with the path</h2>
{_plotly_3d(out)}
<img src="{pngs['part_png']}" alt="part with the path">
</body></html>"""
    (out_dir / "report.html").write_text(doc)
    return {"report": "report.html", **pngs}
