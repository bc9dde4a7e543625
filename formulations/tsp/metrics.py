"""Distance functions between points, vectorised over rows.

Each takes ``a, b : (..., d) float`` and returns ``(...,)`` distances. The TSPLIB metrics follow
TSPLIB95's definitions exactly (``nint`` = round half up, as ``(int)(x + 0.5)``).
"""

from __future__ import annotations

import numpy as np


def euclidean(a, b):
    return np.sqrt(np.sum((np.asarray(a, float) - np.asarray(b, float)) ** 2, axis=-1))


def manhattan(a, b):
    return np.sum(np.abs(np.asarray(a, float) - np.asarray(b, float)), axis=-1)


def chebyshev(a, b):
    """Move time of a gantry whose axes move independently at equal speed (L-infinity)."""
    return np.max(np.abs(np.asarray(a, float) - np.asarray(b, float)), axis=-1)


def euc_2d(a, b):
    return np.floor(euclidean(a, b) + 0.5)


def ceil_2d(a, b):
    return np.ceil(euclidean(a, b))


def att(a, b):
    """TSPLIB pseudo-Euclidean (att48, att532)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    r = np.sqrt(np.sum(d * d, axis=-1) / 10.0)
    t = np.floor(r + 0.5)
    return np.where(t < r, t + 1.0, t)


def _geo_radians(x):
    pi = 3.141592
    deg = np.trunc(x)
    minutes = x - deg
    return pi * (deg + 5.0 * minutes / 3.0) / 180.0


def geo(a, b):
    """TSPLIB geographical distance (coordinates as DDD.MM), kilometres, truncated."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    lat_i, lon_i = _geo_radians(a[..., 0]), _geo_radians(a[..., 1])
    lat_j, lon_j = _geo_radians(b[..., 0]), _geo_radians(b[..., 1])
    rrr = 6378.388
    q1 = np.cos(lon_i - lon_j)
    q2 = np.cos(lat_i - lat_j)
    q3 = np.cos(lat_i + lat_j)
    return np.trunc(rrr * np.arccos(0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3)) + 1.0)


METRICS = {
    "euclidean": euclidean,
    "manhattan": manhattan,
    "chebyshev": chebyshev,
    "euc_2d": euc_2d,
    "ceil_2d": ceil_2d,
    "att": att,
    "geo": geo,
}

#: metrics whose values are integers (exact models may use them without scaling)
INTEGER_METRICS = frozenset({"euc_2d", "ceil_2d", "att", "geo"})
