"""The transition solution: a time-parametrised path, and builders for its pieces.

A :class:`TimedPath` is a list of samples ``(t, q, v)`` over X, Y, Z, E. Between two samples the
motion is taken at constant acceleration along the path (the TOPPRA/trapezoid model), so the
samples carry everything a checker or a G-code writer needs: positions, speeds and the duration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.transition.profiles import trapezoid_phases


@dataclass(frozen=True)
class TimedPath:
    """A time-parametrised transition.

    t_s : (m,) float, s -- sample times, strictly increasing, from 0
    q_mm : (m, 4) float, mm -- X, Y, Z, E (E relative to the start: a retract goes negative)
    v_mm_s : (m, 4) float, mm/s -- velocities at the samples
    duration_s : float, s -- ``t_s[-1] - t_s[0]``
    """

    t_s: np.ndarray
    q_mm: np.ndarray
    v_mm_s: np.ndarray
    duration_s: float

    @property
    def speed_mm_s(self) -> np.ndarray:
        """(m,) float -- path speed in XYZ at the samples."""
        return np.linalg.norm(np.asarray(self.v_mm_s)[:, :3], axis=1)

    def to_dict(self) -> dict:
        return {"duration_s": float(self.duration_s), "t_s": np.asarray(self.t_s).tolist(),
                "q_mm": np.asarray(self.q_mm).tolist(), "v_mm_s": np.asarray(self.v_mm_s).tolist()}


@dataclass
class Samples:
    """Mutable sample lists while a solver assembles its answer (times relative to piece start)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray


def e_block(xyz: np.ndarray, e0: float, de: float, v: float, a: float) -> Samples:
    """Samples of an E-only move of ``de`` mm from rest to rest, the head standing at ``xyz``."""
    t, s, sd = trapezoid_phases(abs(de), v, a)
    sign = 1.0 if de >= 0 else -1.0
    q = np.zeros((t.size, 4))
    q[:, :3] = xyz
    q[:, 3] = e0 + sign * s
    vel = np.zeros((t.size, 4))
    vel[:, 3] = sign * sd
    return Samples(t, q, vel)


def line_block(p0: np.ndarray, p1: np.ndarray, e: float, v: float, a: float) -> Samples:
    """Samples of a straight XYZ move ``p0 -> p1`` from rest to rest (trapezoid phases)."""
    d = np.asarray(p1, float) - np.asarray(p0, float)
    L = float(np.linalg.norm(d))
    u = d / L if L > 0 else np.zeros(3)
    t, s, sd = trapezoid_phases(L, v, a)
    q = np.zeros((t.size, 4))
    q[:, :3] = p0 + s[:, None] * u
    q[:, 3] = e
    vel = np.zeros((t.size, 4))
    vel[:, :3] = sd[:, None] * u
    return Samples(t, q, vel)


def grid_block(path, grid: np.ndarray, sd: np.ndarray, e: float) -> Samples:
    """Samples of a path parametrisation on a grid: ``sd[i]`` is the path speed at ``grid[i]``.

    Between gridpoints the path acceleration is constant, so ``dt = 2 ds / (sd_i + sd_{i+1})``.
    path : callable ``path(s, order) -> (k, 3)`` (a :class:`LineArcPath`)
    """
    s = np.asarray(grid, float)
    sd = np.maximum(np.asarray(sd, float), 0.0)
    with np.errstate(divide="ignore"):
        dt = 2.0 * np.diff(s) / (sd[:-1] + sd[1:])
    t = np.concatenate([[0.0], np.cumsum(dt)])
    q = np.zeros((s.size, 4))
    q[:, :3] = path(s, 0)
    q[:, 3] = e
    vel = np.zeros((s.size, 4))
    vel[:, :3] = path(s, 1) * sd[:, None]
    return Samples(t, q, vel)


def assemble(blocks: list[Samples]) -> TimedPath:
    """Chain blocks in time; a block's first sample repeats the previous block's last one."""
    ts, qs, vs = [], [], []
    t_end = 0.0
    for k, b in enumerate(blocks):
        if b.t.size <= 1 and k > 0:
            continue
        start = 0 if k == 0 else 1
        ts.append(b.t[start:] + t_end)
        qs.append(b.q[start:])
        vs.append(b.v[start:])
        t_end = float(ts[-1][-1]) if ts[-1].size else t_end
    t = np.concatenate(ts)
    return TimedPath(t, np.concatenate(qs), np.concatenate(vs), float(t[-1] - t[0]))
