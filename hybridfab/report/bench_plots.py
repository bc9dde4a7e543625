"""Benchmark plots (matplotlib Agg, imported lazily): performance profiles and gap versus time."""

from __future__ import annotations

import math
from pathlib import Path

from hybridfab.report.bench_analysis import HAS_SOLUTION, StageReport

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


def plot_profile(sr: StageReport, path: Path) -> Path:
    """Dolan-More performance profile: fraction of problems solved within tau x the best time."""
    plt = _pyplot()
    prof = sr.profile()
    finite = [x for v in prof.values() for x in v if math.isfinite(x)]
    tau_max = max(2.0, max(finite) * 1.5) if finite else 2.0
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    col = _colours(sr.labels)
    for lab, ratios in prof.items():
        n = len(ratios)
        if n == 0:
            continue
        xs, ys = [1.0], [0.0]
        for k, r in enumerate(ratios):
            if not math.isfinite(r):
                break
            xs += [r, r]
            ys += [ys[-1], (k + 1) / n]
        xs.append(tau_max)
        ys.append(ys[-1])
        ax.plot(xs, ys, label=lab, color=col[lab], lw=1.8)
    ax.set_xscale("log", base=2)
    ax.set_xlim(1.0, tau_max)
    ax.set_ylim(-0.02, 1.02)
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
            g = (obj - ref) / abs(ref) if ref else (0.0 if obj == ref else None)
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
