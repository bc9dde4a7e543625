"""Benchmark plots (matplotlib Agg, imported lazily): performance profiles over time and over
objective ratio, gap versus time (each run, and quantile bands over seeds)."""

from __future__ import annotations

import math
from pathlib import Path

from hybridfab.report.bench_analysis import HAS_SOLUTION, StageReport, quantiles, rel_gap

#: gaps below this are drawn at this value on the log axis (a zero gap has no logarithm)
GAP_FLOOR = 1e-6


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colours(labels):
    plt = _pyplot()
    cmap = plt.get_cmap("tab10")
    return {lab: cmap(i % 10) for i, lab in enumerate(labels)}


def plot_profile(sr: StageReport, path: Path, *, ratios: bool = False) -> Path:
    """Dolan-More performance profile: fraction of problems solved within tau x the best time
    (``ratios``: whose objective is within tau x the best objective)."""
    plt = _pyplot()
    prof = sr.ratio_profile() if ratios else sr.profile()
    finite = [x for v in prof.values() for x in v if math.isfinite(x)]
    tau_max = max(1.01 if ratios else 2.0, max(finite) * (1.02 if ratios else 1.5)) if finite else 2.0
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    col = _colours(sr.labels)
    for lab, taus in prof.items():
        n = len(taus)
        if n == 0:
            continue
        xs, ys = [1.0], [0.0]
        for k, r in enumerate(taus):
            if not math.isfinite(r):
                break
            xs += [r, r]
            ys += [ys[-1], (k + 1) / n]
        xs.append(tau_max)
        ys.append(ys[-1])
        ax.plot(xs, ys, label=lab, color=col[lab], lw=1.8)
    if not ratios:
        ax.set_xscale("log", base=2)
    ax.set_xlim(1.0, tau_max)
    ax.set_ylim(-0.02, 1.02)
    if ratios:
        ax.set_xlabel("τ (objective / best objective)")
        ax.set_ylabel("fraction of problems")
        ax.set_title(f"{sr.stage}: performance profile over objective ratio")
    else:
        ax.set_xlabel("τ (time / best time)")
        ax.set_ylabel("fraction of problems solved")
        ax.set_title(f"{sr.stage}: performance profile (solved = within {sr.tol:g} of the best)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_gap_time(sr: StageReport, path: Path) -> Path:
    """Gap to the instance's reference versus time, one step curve per row (from its history)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    col = _colours(sr.labels)
    seen = set()
    for r in sr.rows:
        ref = sr.refs[r["instance"]].value
        lab = r["label"]
        pts = []
        for t, obj in r.get("history") or []:
            if obj is None or ref is None:
                continue
            g = rel_gap(obj, ref)
            if g is not None:
                pts.append((max(float(t), 1e-4), max(g, GAP_FLOOR)))
        final = sr.gap(r) if r.get("status") in HAS_SOLUTION else None
        t_end = max(float(r.get("wall_time_s") or 0.0), 1e-4)
        if final is not None:
            pts.append((t_end, max(final, GAP_FLOOR)))
        if not pts:
            continue
        xs, ys = [], []
        for t, g in sorted(pts):
            if xs:
                xs.append(t)
                ys.append(ys[-1])
            xs.append(t)
            ys.append(g)
        kw = {"label": lab} if lab not in seen else {}
        seen.add(lab)
        ax.plot(xs, ys, color=col[lab], lw=1.0, alpha=0.6, **kw)
        ax.plot(xs[-1:], ys[-1:], "o", color=col[lab], ms=3)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"gap to reference (floor {GAP_FLOOR:g})")
    ax.set_title(f"{sr.stage}: gap versus time")
    ax.grid(True, alpha=0.3, which="both")
    if seen:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_ratio_profile(sr: StageReport, path: Path) -> Path:
    return plot_profile(sr, path, ratios=True)


def _gap_at(row: dict, ref: float | None, ts) -> list[float | None]:
    """The row's incumbent gap at each time of ``ts`` (None before its first incumbent)."""
    pts = sorted((float(t), v) for t, v in row.get("history") or [] if v is not None)
    out = []
    for t in ts:
        v = None
        for tt, vv in pts:
            if tt <= t:
                v = vv if v is None else min(v, vv)
        if v is None and row.get("status") in HAS_SOLUTION and t >= float(row.get("wall_time_s") or 0.0):
            v = row.get("objective")
        out.append(rel_gap(v, ref) if v is not None else None)
    return out


def plot_gap_bands(sr: StageReport, path: Path) -> Path:
    """Per solver, the median gap to the reference versus time, with the 10-90 % band over its
    runs (seeds and instances): the spread over seeds."""
    import numpy as np

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    col = _colours(sr.labels)
    t_max = max([float(r.get("wall_time_s") or 0.0) for r in sr.rows] + [1e-3])
    ts = np.geomspace(1e-4, max(t_max, 2e-4), 60)
    drawn = False
    for lab in sr.labels:
        rows = [r for r in sr.rows if r["label"] == lab]
        curves = [_gap_at(r, sr.refs[r["instance"]].value, ts) for r in rows]
        med, lo, hi, xs = [], [], [], []
        for k, t in enumerate(ts):
            vals = [1.0 if c[k] is None else min(max(c[k], GAP_FLOOR), 1.0) for c in curves]
            q = quantiles(vals)
            if q is None:
                continue
            xs.append(t)
            lo.append(q[0])
            med.append(q[1])
            hi.append(q[2])
        if not xs:
            continue
        seeds = len({r.get("seed", 0) for r in rows})
        ax.plot(xs, med, color=col[lab], lw=1.6, label=f"{lab} ({len(rows)} runs, {seeds} seeds)")
        ax.fill_between(xs, lo, hi, color=col[lab], alpha=0.2, lw=0)
        drawn = True
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"gap to reference (1 = no solution; floor {GAP_FLOOR:g})")
    ax.set_title(f"{sr.stage}: median gap and 10-90 % band over runs")
    ax.grid(True, alpha=0.3, which="both")
    if drawn:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
