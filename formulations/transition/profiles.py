"""Closed-form velocity profiles along straight moves (pure, vectorised numpy).

The block model shared by Marlin, grbl, Klipper and PrusaSlicer: a
straight move of length ``L`` with cruise speed ``v`` and acceleration ``a`` runs a trapezoid,
or a triangle when ``L < v^2 / a`` (rest to rest). Per-axis box limits become block limits by
PrusaSlicer's GCodeProcessor rules: ``v = min_k vmax_k / |u_k|`` and ``a = min_k amax_k / |u_k|``
over the move's unit vector ``u``, optionally capped by a path (vector) limit.

:func:`stop_time_batch` is the ``stop`` transition model for many transitions at once: a
rest-to-rest trapezoid per straight segment, zero speed at every corner -- the exact time optimum
of a sharp-cornered polyline. :func:`closed_form_time` is the thesis' eq. 3-15..3-20.
"""

from __future__ import annotations

import numpy as np


def axis_limited(unit: np.ndarray, limits: np.ndarray, path_cap: float | None = None) -> np.ndarray:
    """Largest scalar ``x`` with ``x |unit_k| <= limits_k`` on every axis (and ``x <= path_cap``).

    unit : (..., k) float -- unit direction vectors (any norm works: the rule is linear)
    limits : (k,) float -- per-axis limit (mm/s or mm/s^2)
    returns (...,) float
    """
    u = np.abs(np.asarray(unit, dtype=float))
    lim = np.asarray(limits, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(u > 0, lim / np.where(u > 0, u, 1.0), np.inf)
    out = np.min(ratio, axis=-1)
    if path_cap is not None:
        out = np.minimum(out, path_cap)
    return out


def segment_limits(delta: np.ndarray, vmax: np.ndarray, amax: np.ndarray,
                   path_vmax: float | None = None, path_amax: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Length, cruise speed and acceleration of straight moves.

    delta : (..., k) float, mm -- move vectors (XYZ, k = 3)
    vmax, amax : (k,) float -- per-axis limits, mm/s and mm/s^2
    returns length (...,) mm, v (...,) mm/s, a (...,) mm/s^2 (inf where length is 0)
    """
    d = np.abs(np.asarray(delta, dtype=float))
    length = np.sqrt(np.einsum("...k,...k->...", d, d))
    nz = d > 0
    # x |u_k| <= lim_k with u = d / L  <=>  x <= L lim_k / |d_k|: no unit vectors needed
    inv = np.divide(1.0, d, out=np.full(d.shape, np.inf), where=nz)
    with np.errstate(invalid="ignore"):      # 0 * inf for zero-length moves, replaced below
        v = length * np.min(inv * np.asarray(vmax, dtype=float), axis=-1)
        a = length * np.min(inv * np.asarray(amax, dtype=float), axis=-1)
    zero = length == 0
    if np.any(zero):
        v = np.where(zero, np.inf, v)
        a = np.where(zero, np.inf, a)
    if path_vmax is not None:
        v = np.minimum(v, path_vmax)
    if path_amax is not None:
        a = np.minimum(a, path_amax)
    return length, v, a


def rest_to_rest_time(length, v, a) -> np.ndarray:
    """Minimum time of a straight move from rest to rest (trapezoid or triangle).

    length : (...,) float, mm;  v : cruise limit, mm/s;  a : acceleration limit, mm/s^2
    returns (...,) float, s (0 where length is 0)
    """
    L = np.asarray(length, dtype=float)
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        tri = L * a < v * v
        t_tri = 2.0 * np.sqrt(L / a)
        t_trap = L / v + v / a
        out = np.where(tri, t_tri, t_trap)
    return np.where(L > 0, out, 0.0)


def closed_form_time(length, v_motion, v_max, a_max) -> np.ndarray:
    """The thesis' transition time (eq. 3-15..3-20): a move that starts and ends at ``v_motion``.

    ``C = (v_max^2 - v_motion^2) / a_max``; a triangle when ``L <= C``:
    ``T = 2 (sqrt(v_motion^2 + a L) - v_motion) / a``, else a trapezoid
    ``T = L / v_max + (v_max - v_motion)^2 / (a_max v_max)``.
    """
    L = np.asarray(length, dtype=float)
    vm = np.asarray(v_motion, dtype=float)
    v = np.asarray(v_max, dtype=float)
    a = np.asarray(a_max, dtype=float)
    C = (v * v - vm * vm) / a
    tri = 2.0 * (np.sqrt(vm * vm + a * L) - vm) / a
    trap = L / v + (v - vm) ** 2 / (a * v)
    return np.where(L <= C, tri, trap)


def stop_time_batch(waypoints: np.ndarray, vmax: np.ndarray, amax: np.ndarray,
                    path_vmax: float | None = None, path_amax: float | None = None,
                    extra_s=0.0) -> np.ndarray:
    """``stop`` transition times of many polylines at once.

    waypoints : (B, n, 3) float, mm -- B polylines of n points; pad shorter ones by repeating
        their last point (a zero-length segment costs nothing)
    vmax, amax : (3,) float -- per-axis limits X, Y, Z (mm/s, mm/s^2)
    path_vmax, path_amax : optional vector caps along the move (travel feed, travel accel)
    extra_s : float or (B,) -- time added per transition (retract + unretract, see
        :func:`retract_time`)
    returns (B,) float, s
    """
    w = np.asarray(waypoints, dtype=float)
    if w.ndim == 2:
        w = w[None]
    L, v, a = segment_limits(np.diff(w, axis=1), vmax, amax, path_vmax, path_amax)
    return rest_to_rest_time(L, v, a).sum(axis=1) + extra_s


def lift_travel_time_batch(start: np.ndarray, end: np.ndarray, z_safe_mm, vmax: np.ndarray,
                           amax: np.ndarray, path_vmax: float | None = None,
                           path_amax: float | None = None, extra_s=0.0) -> np.ndarray:
    """``stop`` time of the standard transition: lift to ``z_safe``, straight travel, lower.

    start, end : (B, 3) float, mm;  z_safe_mm : float or (B,) -- travel height (a point already
    above it is not lifted).  Equivalent to :func:`stop_time_batch` on the waypoints of
    :func:`~formulations.transition.problem.transition_waypoints` without via points.
    """
    s = np.atleast_2d(np.asarray(start, dtype=float))
    e = np.atleast_2d(np.asarray(end, dtype=float))
    zs = np.broadcast_to(np.asarray(z_safe_mm, dtype=float), s.shape[:1])
    z1 = np.maximum(zs, s[:, 2])
    z2 = np.maximum(zs, e[:, 2])
    w = np.stack([s, np.c_[s[:, :2], z1], np.c_[e[:, :2], z2], e], axis=1)
    return stop_time_batch(w, vmax, amax, path_vmax, path_amax, extra_s)


def retract_time(retract_mm: float, v: float, a: float) -> float:
    """Time of one E-only retract (or unretract) of ``retract_mm`` from rest to rest, s."""
    return float(rest_to_rest_time(abs(retract_mm), v, a))


def trapezoid_phases(length: float, v: float, a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase boundaries of a rest-to-rest straight move: times, distances and speeds.

    returns t (k,) s, s (k,) mm, sd (k,) mm/s with k = 4 (trapezoid) or 3 (triangle); the
    speed is linear in time between them (constant acceleration).
    """
    if length <= 0:
        return np.zeros(1), np.zeros(1), np.zeros(1)
    if length * a <= v * v * (1 + 1e-12):   # no cruise phase (or one of zero length)
        vp = float(np.sqrt(a * length))
        tp = vp / a
        return np.array([0.0, tp, 2 * tp]), np.array([0.0, length / 2, length]), np.array([0.0, vp, 0.0])
    ta = v / a
    da = 0.5 * v * ta
    tc = (length - 2 * da) / v
    return (np.array([0.0, ta, ta + tc, 2 * ta + tc]), np.array([0.0, da, length - da, length]),
            np.array([0.0, v, v, 0.0]))
