"""Plots of a plate layout: top view (thesis Fig. 5.1-4) and solver convergence (Fig. 5.1-5).

matplotlib is imported inside the functions (Agg backend, no display needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_layout(layout, path: str | Path) -> Path:
    """Top view: the bed, each part's outline, minimum and collision rectangles, the tour."""
    from matplotlib.patches import Polygon, Rectangle

    plt = _plt()
    bed = layout.machine.bed
    fig, ax = plt.subplots(figsize=(8, 8 * bed.y_mm / bed.x_mm + 0.6))
    ax.add_patch(Rectangle((0, 0), bed.x_mm, bed.y_mm, fill=False, lw=2, color="black"))
    cmap = plt.get_cmap("tab10")
    centres = []
    for p in layout.parts:
        col = cmap(p.spec % 10)
        ax.add_patch(Polygon(p.footprint, closed=True, alpha=0.45, color=col))
        x0, y0, x1, y1 = p.min_rect
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color=col, lw=1.2))
        x0, y0, x1, y1 = p.collision_rect
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color=col, lw=0.8, ls="--"))
        c = ((p.collision_rect[0] + p.collision_rect[2]) / 2, (p.collision_rect[1] + p.collision_rect[3]) / 2)
        centres.append(c)
        ax.text(c[0], c[1], f"{p.name}\n#{p.copy}", ha="center", va="center", fontsize=7)
    if len(centres) > 1:
        t = list(layout.tour) + [layout.tour[0]]
        pts = np.array([centres[i] for i in t])
        ax.plot(pts[:, 0], pts[:, 1], "-o", color="crimson", lw=1.2, ms=3, label="tour")
        ax.legend(loc="upper right", fontsize=8)
    cost = layout.pack_result.objective if layout.pack_result is not None else None
    title = f"{layout.machine.name}: {len(layout.parts)} parts, strategy {layout.strategy.name}"
    if cost is not None:
        title += f", tour {cost:.4g}"
    ax.set_title(title, fontsize=10)
    ax.set_xlim(-0.05 * bed.x_mm, 1.05 * bed.x_mm)
    ax.set_ylim(-0.05 * bed.y_mm, 1.05 * bed.y_mm)
    ax.set_aspect("equal")
    ax.set_xlabel("X (mm)")
    ax.set_ylabel("Y (mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_convergence(results, path: str | Path, stage: str | None = "pack") -> Path:
    """Incumbent objective against time for every Result with a history (pack stage by default)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    drawn = 0
    for r in results:
        if stage is not None and r.stage != stage:
            continue
        h = np.array(r.history, dtype=float).reshape(-1, 2)
        if len(h) == 0:
            continue
        t = np.r_[h[:, 0], r.wall_time_s]
        v = np.r_[h[:, 1], h[-1, 1]]
        ax.step(t, v, where="post", label=f"{r.stage}/{r.solver}")
        if r.bound is not None:
            ax.axhline(r.bound, ls=":", color="gray", lw=1, label=f"{r.solver} bound")
        drawn += 1
    if not drawn:
        ax.text(0.5, 0.5, "no iterative solver history", ha="center", va="center", transform=ax.transAxes)
    else:
        ax.legend(fontsize=8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("best objective")
    ax.set_title("convergence")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
