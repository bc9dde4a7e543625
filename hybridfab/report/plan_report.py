"""``report.html`` of a print plan: self-contained HTML, every image an embedded base64 PNG.

Sections: the layout (top view, thesis Fig. 5.1-4), the toolpath with printing in blue and the
moves between parts in red (Fig. 5.1-9), the printing / transition / total time of every
strategy evaluated (Tables 10 and 12), solver convergence, and the verifier's verdict.
"""

from __future__ import annotations

import base64
import html
import io
import tempfile
from pathlib import Path

import numpy as np

from hybridfab.report.layout_plots import _plt


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    _plt().close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(b64: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}" style="max-width:100%">'


def _layout_png(layout, machine, footprints, names) -> str:
    if layout is not None:
        from hybridfab.report.layout_plots import plot_layout

        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "layout.png"
            plot_layout(layout, p)
            return base64.b64encode(p.read_bytes()).decode("ascii")
    from matplotlib.patches import Polygon, Rectangle

    plt = _plt()
    bed = machine.bed
    fig, ax = plt.subplots(figsize=(7, 7 * bed.y_mm / bed.x_mm + 0.5))
    ax.add_patch(Rectangle((0, 0), bed.x_mm, bed.y_mm, fill=False, lw=2))
    for k, (f, n) in enumerate(zip(footprints, names)):
        if f.geom_type == "Polygon":
            ax.add_patch(Polygon(np.asarray(f.exterior.coords), alpha=0.5, color=plt.get_cmap("tab10")(k % 10)))
            c = f.centroid
            ax.text(c.x, c.y, n, ha="center", va="center", fontsize=7)
    ax.set_xlim(0, bed.x_mm)
    ax.set_ylim(0, bed.y_mm)
    ax.set_aspect("equal")
    ax.set_title("parts on the bed (footprints from the G-code)")
    return _png(fig)


def _carvings_png(h: dict, machine, footprints, names) -> str:
    """Plan view: the parts' footprints and, on them, the carved strokes."""
    from matplotlib.patches import Polygon

    plt = _plt()
    polys = [np.asarray(f.exterior.coords) for f in footprints if f.geom_type == "Polygon"]
    lo = np.min([p.min(0) for p in polys], axis=0) - 10 if polys else np.zeros(2)
    hi = np.max([p.max(0) for p in polys], axis=0) + 10 if polys else np.array([machine.bed.x_mm, machine.bed.y_mm])
    fig, ax = plt.subplots(figsize=(7, 7 * (hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-9) + 0.6))
    for f, n in zip(footprints, names):
        if f.geom_type == "Polygon":
            ax.add_patch(Polygon(np.asarray(f.exterior.coords), alpha=0.25, color="tab:blue"))
            ax.text(f.centroid.x, f.bounds[1] - 2, n, ha="center", va="top", fontsize=7)
    for k, c in enumerate(h["carvings"]):
        xy = np.array([[np.nan, np.nan] if p is None else p for p in c.get("trace_xy") or []], float)
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], lw=0.8, color="k")
            i = int(np.flatnonzero(np.isfinite(xy[:, 0]))[0])
            ax.annotate(f"{k + 1}", xy[i], fontsize=9, color="tab:red", fontweight="bold")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_title("carvings on the placed parts (bed frame; numbers: carving order)")
    return _png(fig)


def _hybrid_section(h, machine, footprints, names) -> str:
    """The hybrid job: the carvings on the parts and the job's timeline."""
    if not h:
        return ""
    rows, t = [], h["print_s"] + h["switch_s"]
    for c in h["carvings"]:
        what = f"text {c['text']!r}" if c.get("text") else Path(c.get("image") or "").name
        rows.append(f"<tr><td>{html.escape(c['name'])}</td><td>{html.escape(what)}</td><td>{c['depth_mm']:g}</td>"
                    f"<td>{t / 60:.2f}</td><td>{c['time_s'] / 60:.2f}</td><td>{html.escape(c['file'])}</td></tr>")
        t += c["time_s"]
    return f"""<h2>Hybrid job</h2>
<p>Printing {h['print_s'] / 60:.2f} min, {h['switches']} head switch(es) {h['switch_s'] / 60:.2f} min,
{len(h['carvings'])} carvings {h['carve_s'] / 60:.2f} min; total <b>{h['total_s'] / 60:.2f} min</b>
(controller: {html.escape(h['controller'])}).</p>
{_img(_carvings_png(h, machine, footprints, names), 'carvings')}
<table><tr><th>carving</th><th>what</th><th>depth (mm)</th><th>starts at (min)</th><th>time (min)</th><th>program</th></tr>
{''.join(rows)}</table>"""


def _toolpath_png(plate, schedule, max_points: int = 150_000) -> str:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    plt = _plt()
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    n_pts = sum(len(p.xyz) for part in plate.parts for lay in part.layers for p in lay.paths() if not p.is_travel)
    step = max(1, int(np.ceil(n_pts / max_points)))
    segs = []
    for part in plate.parts:
        for j, lay in enumerate(part.layers):
            if j % step:
                continue
            for p in lay.paths():
                if not p.is_travel and len(p.xyz) > 1:
                    segs.append(p.xyz)        # one polyline per path (not per segment): fast to draw
    if segs:
        ax.add_collection(Line3DCollection(segs, colors="tab:blue", linewidths=0.3))
    red = [W for W, inter in zip(schedule.waypoints, schedule.inter) if W is not None and inter]
    if red:
        ax.add_collection(Line3DCollection(red, colors="red", linewidths=0.6))
    pts = np.vstack([s.reshape(-1, 3) for s in segs + red]) if (segs or red) else np.zeros((1, 3))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0, max(hi[2], 1.0))
    ax.set_xlabel("X (mm)")
    ax.set_ylabel("Y (mm)")
    ax.set_zlabel("Z (mm)")
    ax.set_title(f"{schedule.label}: printing (blue{'' if step == 1 else f', every {step}th layer'}), "
                 f"{schedule.transitions} moves between parts (red)", fontsize=9)
    return _png(fig)


def _convergence_png(results) -> str | None:
    plt = _plt()
    drawn = [r for r in results if len(np.asarray(r.history, dtype=float).reshape(-1, 2)) > 0]
    if not drawn:
        return None
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in drawn:
        h = np.asarray(r.history, dtype=float).reshape(-1, 2)
        v = h[:, 1] / h[0, 1] if h[0, 1] else h[:, 1]
        ax.step(np.r_[h[:, 0], r.wall_time_s], np.r_[v, v[-1]], where="post", label=f"{r.stage}/{r.solver}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("best objective / first")
    ax.set_title("solver convergence (each normalised by its first incumbent)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


def _table(comparison: dict, chosen: str) -> str:
    rows = ["<tr><th>strategy</th><th>printing (min)</th><th>cooling slowdown (min)</th>"
            "<th>layer moves (min)</th><th>inter-part transitions</th><th>transition (min)</th>"
            "<th>transition share</th><th>total (min)</th></tr>"]
    for k, v in comparison.items():
        if "infeasible" in v:
            rows.append(f"<tr><td>{html.escape(k)}</td><td colspan=7>impossible: {html.escape(v['infeasible'])}</td></tr>")
            continue
        if "not_built" in v:
            rows.append(f"<tr><td>{html.escape(k)}</td><td colspan=7>{html.escape(v['not_built'])}</td></tr>")
            continue
        mark = " <b>(chosen)</b>" if k == chosen else ""
        share = v["transition_s"] / v["total_s"] if v["total_s"] else 0.0
        rows.append(f"<tr><td>{html.escape(k)}{mark}</td><td>{v['print_s'] / 60:.2f}</td>"
                    f"<td>{v['cooling_s'] / 60:.2f}</td><td>{v['travel_s'] / 60:.2f}</td>"
                    f"<td>{v['transitions']}</td><td>{v['transition_s'] / 60:.3f}</td>"
                    f"<td>{100 * share:.2f} %</td><td>{v['total_s'] / 60:.2f}</td></tr>")
    return "<table>" + "".join(rows) + "</table>"


def _num(x, fmt: str = ".6g") -> str:
    return "-" if x is None else format(x, fmt)


def _run_log_rows(calls, results) -> str:
    """One row per stage call of the run log (an evaluator's row says which one and what it
    covered); without a run log, one row per Result."""
    e = html.escape
    if calls is None:
        return "".join(f"<tr><td>{e(r.stage)}</td><td></td><td>{e(r.solver)}</td><td>{r.status}</td>"
                       f"<td>{_num(r.objective)}</td><td>{_num(r.bound)}</td><td>{r.wall_time_s:.3f}</td></tr>"
                       for r in results)
    rows = []
    for c in calls:
        label = e(c.get("call", "")) + (f" ({e(c['part'])})" if c.get("part") else "")
        if "evaluator" in c:
            what = ", ".join(f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in c.items()
                             if k in ("moves", "bands", "total_s", "why", "note"))
            rows.append(f"<tr><td>{e(c['stage'])}</td><td>{label}</td><td>evaluator {e(c['evaluator'])}</td>"
                        f"<td colspan=4>{e(what)}</td></tr>")
            continue
        solver = e(c["solver"]) + (f" (chain {e(', '.join(c['chain']))})" if len(c["chain"]) > 1 else "")
        rows.append(f"<tr><td>{e(c['stage'])}</td><td>{label}</td><td>{solver}</td><td>{e(c['status'])}</td>"
                    f"<td>{_num(c['objective'])}</td><td>{_num(c['bound'])}</td><td>{c['wall_time_s']:.3f}</td></tr>")
    return "".join(rows)


def write_report(path, data: dict, outcome, plate, machine, footprints, names, layout=None) -> Path:
    results = list(layout.results if layout is not None else []) + list(outcome.results)
    s = outcome.schedule
    v = data.get("verdict")
    verdict = "not run" if v is None else ("OK: no violation" if v["ok"] else
                                           f"FAILED: {len(v['violations'])} violation(s)")
    vlist = "" if not v or v["ok"] else "<ul>" + "".join(
        f"<li>line {x['line']}: {html.escape(x['kind'])}: {html.escape(x['message'])}</li>"
        for x in v["violations"][:50]) + "</ul>"
    if v is not None and v.get("overhangs") is not None:
        from hybridfab.gcode.overhang import describe

        vlist += f"<p>{html.escape(describe(v['overhangs']))}</p>"
    conv = _convergence_png(results)
    parts = "".join(f"<tr><td>{html.escape(p['name'])}</td><td>{p['height_mm']:.1f}</td><td>{p['layers']}</td>"
                    f"<td>{p['time_s'] / 60:.2f}</td><td>{p['extruded_mm']:.0f}</td></tr>" for p in data["parts"])
    res_rows = _run_log_rows((data.get("run_log") or {}).get("calls"), results)
    est = data.get("estimate")
    est_s = "" if not est else (f"<p>Estimator on the written G-code: {est['total_s'] / 60:.2f} min "
                                f"({100 * est['relative_difference']:+.2f} % against the plan's "
                                f"{est['plan_total_s'] / 60:.2f} min).</p>")
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>hybridfab print plan</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}td:first-child{{text-align:left}}</style></head><body>
<h1>Print plan</h1>
<p>Machine <b>{html.escape(machine.name)}</b>, {len(plate.parts)} parts, strategy <b>{html.escape(s.label)}</b>.
{html.escape(outcome.reason)}</p>
<p>Printing {s.print_s / 60:.2f} min, cooling slowdown {s.cooling_s / 60:.2f} min, moves between layers of a part
{s.travel_s / 60:.2f} min, {s.transitions} inter-part transitions {s.transition_s / 60:.3f} min;
total <b>{s.total_s / 60:.2f} min</b>.</p>{est_s}
<h2>Strategies (printing / transition / total, as thesis Tables 10 and 12)</h2>{_table(data['comparison'], s.label)}
<h2>Layout</h2>{_img(_layout_png(layout, machine, footprints, names), 'layout')}
<h2>Toolpath</h2>{_img(_toolpath_png(plate, s), 'toolpath')}
<h2>Parts</h2><table><tr><th>part</th><th>height (mm)</th><th>layers</th><th>time (min)</th><th>filament (mm)</th></tr>{parts}</table>
<h2>Solver results</h2><table><tr><th>stage</th><th>call</th><th>solver</th><th>status</th><th>objective</th><th>bound</th><th>time (s)</th></tr>{res_rows}</table>
{_img(conv, 'convergence') if conv else '<p>No iterative solver history.</p>'}
<h2>Verifier</h2><p>{html.escape(verdict)}</p>{vlist}
{_hybrid_section(data.get("hybrid"), machine, footprints, names)}
</body></html>"""
    Path(path).write_text(doc)
    return Path(path)
