"""Plot of a flattened patch coloured by area error (matplotlib, imported inside the function)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_flattening(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, path: str | Path,
                    title: str = "") -> Path:
    """Write a PNG/SVG/PDF of the 2D mesh, faces coloured by signed relative area error.

    vertices : (n, 3) float, mm; faces : (m, 3) int; uv : (n, 2) float, mm.
    Flipped faces (error ≤ −1) are outlined in black.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from formulations.flatten import face_area_error

    err = face_area_error(vertices, faces, uv)
    lim = max(float(np.percentile(np.abs(err), 99)), 1e-6)
    fig, ax = plt.subplots(figsize=(7, 7), dpi=120)
    polys = PolyCollection(np.asarray(uv)[np.asarray(faces)], array=err, cmap="coolwarm",
                           edgecolors="face", linewidths=0.2)
    polys.set_clim(-lim, lim)
    ax.add_collection(polys)
    flipped = err <= -1.0
    if flipped.any():
        ax.add_collection(PolyCollection(np.asarray(uv)[np.asarray(faces)[flipped]], facecolors="none",
                                         edgecolors="black", linewidths=0.8))
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("u (mm)")
    ax.set_ylabel("v (mm)")
    fig.colorbar(polys, ax=ax, shrink=0.8, label="relative area error (s²a − A)/A")
    ax.set_title(title or "flattened patch")
    out = Path(path)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out
