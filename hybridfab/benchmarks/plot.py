"""Gap-versus-time plot of benchmark rows (matplotlib, Agg backend, imported on use only)."""

from __future__ import annotations

import math
from pathlib import Path


def plot_gap_vs_time(stage: str, rows, refs: dict, path) -> Path:
    """One point per run at (wall time, final gap), and its incumbent history as a step line.

    Gaps are relative to each instance's reference (see harness.references), in percent on a
    symmetric log axis so that 0 % (proven optimum) stays visible.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.5, 5), dpi=110)
    top = 1.0
    solvers = list(dict.fromkeys(r["solver"] for r in rows))
    colors = {s: plt.cm.tab10(k % 10) for k, s in enumerate(solvers)}
    instances = list(dict.fromkeys(r["instance"] for r in rows))
    markers = {name: "os^Dv<>pP*X"[k % 11] for k, name in enumerate(instances)}
    for r in rows:
        ref = refs.get(r["instance"], (None, ""))[0]
        if r["objective"] is None or ref is None or ref == 0:
            continue
        c = colors[r["solver"]]
        hist = [(t, v) for t, v in r.get("history") or [] if v is not None]
        if hist:
            ts = [max(t, 1e-4) for t, _ in hist] + [max(r["wall_time_s"], 1e-4)]
            gs = [100 * (v - ref) / abs(ref) for _, v in hist]
            gs.append(100 * (r["objective"] - ref) / abs(ref))
            ax.step(ts, gs, where="post", color=c, alpha=0.35, lw=1)
        gap = 100 * (r["objective"] - ref) / abs(ref)
        if math.isfinite(gap):
            top = max(top, gap)
            ax.scatter(max(r["wall_time_s"], 1e-4), gap, color=c, marker=markers[r["instance"]],
                       edgecolor="k", linewidth=0.4, zorder=3)
    for s in solvers:
        ax.plot([], [], color=colors[s], lw=3, label=s)
    for name in instances:
        ax.scatter([], [], color="grey", marker=markers[name], label=name)
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.set_ylim(-0.02, top * 2.0)
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("gap to reference (%)")
    ax.set_title(f"{stage}: gap vs time (lines: incumbent history)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
