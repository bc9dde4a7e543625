"""The transition stage: move from one printed point to the next in minimum time.

A transition retracts the filament, lifts to a safe height, travels (with corners), lowers and
unretracts (thesis §3.5). The instance is the waypoint polyline with per-axis velocity
and acceleration limits (X, Y, Z, E), optional vector caps along the move (the firmware's travel
feed rate and travel acceleration), an E-only retract/unretract at rest at either end, the safe
height and the corner deviation δ a rounded path may take.

Solution: a :class:`~formulations.transition.timed.TimedPath`. Objective: its duration,
recomputed from the samples. Violations: an axis beyond its velocity or acceleration limit (more
than ``limit_rtol``), a sample further than δ from the polyline, below the safe height away
from the start and end columns, below the lower print height anywhere, XYZ motion while the
filament is not retracted, not at rest at either end, or not at the end points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from formulations.base import frozen_array
from formulations.errors import InvalidProblem
from formulations.tolerances import TOL
from formulations.transition.path import dedupe
from formulations.transition.timed import TimedPath


def transition_waypoints(start, end, z_safe_mm: float | None, via=None) -> np.ndarray:
    """The standard transition polyline: start, lift to ``z_safe_mm``, via points, lower, end.

    start, end : (3,) float, mm -- the last printed point and the next one
    z_safe_mm : float or None -- travel height (None: no lift); a point already above it is
        not lifted
    via : (k, 2) or (k, 3) float, mm, or None -- intermediate travel corners (XY at the safe
        height, or XYZ as given)
    returns (n, 3) float, mm, without repeated consecutive points
    """
    s = np.asarray(start, dtype=float).reshape(3)
    e = np.asarray(end, dtype=float).reshape(3)
    pts = [s]
    if z_safe_mm is not None and s[2] < z_safe_mm:
        pts.append(np.array([s[0], s[1], z_safe_mm]))
    if via is not None:
        v = np.atleast_2d(np.asarray(via, dtype=float))
        if v.shape[1] == 2:
            zv = z_safe_mm if z_safe_mm is not None else max(s[2], e[2])
            v = np.c_[v, np.full(len(v), zv)]
        pts.extend(v)
    if z_safe_mm is not None and e[2] < z_safe_mm:
        pts.append(np.array([e[0], e[1], z_safe_mm]))
    pts.append(e)
    return dedupe(np.array(pts))


def _point_polyline_distance(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(m,) distance of points p (m, 3) to the polyline w (n, 3)."""
    a = w[:-1][None]                      # (1, k, 3)
    d = (w[1:] - w[:-1])[None]
    ap = p[:, None, :] - a                # (m, k, 3)
    dd = np.sum(d * d, axis=2)
    t = np.clip(np.sum(ap * d, axis=2) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    closest = a + t[..., None] * d
    return np.min(np.linalg.norm(p[:, None, :] - closest, axis=2), axis=1)


@dataclass(frozen=True)
class TransitionProblem:
    """One transition (thesis §3.5, eq. 3-15..3-20 for the closed form).

    waypoints : (n, 3) float, mm -- the polyline, start and end included (see
        :func:`transition_waypoints`)
    vmax_mm_s : (4,) float -- X, Y, Z, E maximum feed rates
    amax_mm_s2 : (4,) float -- X, Y, Z, E maximum accelerations
    path_vmax_mm_s : float or None -- cap on the XYZ speed (travel feed rate)
    path_amax_mm_s2 : float or None -- cap on the acceleration along the path (travel accel.)
    deviation_mm : float -- δ, how far a rounded path may leave the polyline (0: follow it)
    z_safe_mm : float or None -- the head stays at or above it except within
        ``lift_radius_mm`` (horizontally) of the start and end points, where it lifts off and
        lands on the part it belongs to (and never goes below that point's height)
    retract_mm : float -- filament retracted (E-only, at rest) before and restored after
    retract_speed_mm_s, retract_accel_mm_s2 : float or None -- E-only move limits (default: the
        E axis maxima)
    limit_rtol : float -- relative tolerance on velocity/acceleration limits
    cost : ``"duration"`` -- the only cost of the stage (its ``cost_kind()``)
    """

    stage: ClassVar[str] = "transition"

    waypoints: np.ndarray
    vmax_mm_s: np.ndarray
    amax_mm_s2: np.ndarray
    path_vmax_mm_s: float | None = None
    path_amax_mm_s2: float | None = None
    deviation_mm: float = 0.0
    z_safe_mm: float | None = None
    lift_radius_mm: float = 5.0
    retract_mm: float = 0.0
    retract_speed_mm_s: float | None = None
    retract_accel_mm_s2: float | None = None
    limit_rtol: float = 5e-3
    name: str = ""
    cost: str = "duration"

    def cost_kind(self) -> str:
        """``"duration"``: the move's time is what every transition solver minimises."""
        return self.cost

    def __post_init__(self):
        if self.cost != "duration":
            raise InvalidProblem(f"a transition's cost is its duration (cost = \"duration\"), got {self.cost!r}")
        w = frozen_array(self.waypoints, float, 2, "waypoints")
        if w.shape[1] != 3 or w.shape[0] < 2:
            raise InvalidProblem(f"waypoints must be (n >= 2, 3), got shape {w.shape}")
        object.__setattr__(self, "waypoints", w)
        for label in ("vmax_mm_s", "amax_mm_s2"):
            a = frozen_array(getattr(self, label), float, 1, label)
            if a.shape != (4,) or np.any(a <= 0):
                raise InvalidProblem(f"{label} must be 4 positive values (X, Y, Z, E), got {a.tolist()}")
            object.__setattr__(self, label, a)
        for label in ("path_vmax_mm_s", "path_amax_mm_s2", "retract_speed_mm_s", "retract_accel_mm_s2"):
            v = getattr(self, label)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise InvalidProblem(f"{label} must be positive or None, got {v}")
        if not (self.deviation_mm >= 0 and np.isfinite(self.deviation_mm)):
            raise InvalidProblem(f"deviation_mm must be >= 0, got {self.deviation_mm}")
        if self.retract_mm < 0:
            raise InvalidProblem(f"retract_mm must be >= 0, got {self.retract_mm}")
        if self.lift_radius_mm < 0:
            raise InvalidProblem(f"lift_radius_mm must be >= 0, got {self.lift_radius_mm}")
        if self.z_safe_mm is not None:
            below = self._floor(w) - TOL.position_mm > w[:, 2]
            if np.any(below):
                i = int(np.argmax(below))
                raise InvalidProblem(f"waypoint {i} (z = {w[i, 2]:g} mm) is below the safe height "
                                     f"{self.z_safe_mm:g} mm away from the start and end points")

    # -- limits ------------------------------------------------------------------------------
    @property
    def e_speed_mm_s(self) -> float:
        v = float(self.vmax_mm_s[3])
        return v if self.retract_speed_mm_s is None else min(v, self.retract_speed_mm_s)

    @property
    def e_accel_mm_s2(self) -> float:
        a = float(self.amax_mm_s2[3])
        return a if self.retract_accel_mm_s2 is None else min(a, self.retract_accel_mm_s2)

    def _floor(self, xyz: np.ndarray) -> np.ndarray:
        """(m,) lowest allowed z at the points' XY."""
        w = self.waypoints
        z0, z1 = float(w[0, 2]), float(w[-1, 2])
        floor = np.full(xyz.shape[0], min(z0, z1))
        if self.z_safe_mm is None:
            return floor
        r0 = np.linalg.norm(xyz[:, :2] - w[0, :2], axis=1)
        r1 = np.linalg.norm(xyz[:, :2] - w[-1, :2], axis=1)
        near0 = r0 <= self.lift_radius_mm + TOL.position_mm
        near1 = r1 <= self.lift_radius_mm + TOL.position_mm
        floor = np.where(near0 | near1, floor, self.z_safe_mm)
        floor = np.where(near0 & ~near1, z0, floor)
        floor = np.where(near1 & ~near0, z1, floor)
        return floor

    # -- evaluation ----------------------------------------------------------------------------
    def objective(self, sol: TimedPath) -> float:
        """Duration of the time-parametrised path, s (from its samples)."""
        t = np.asarray(sol.t_s, dtype=float)
        return float(t[-1] - t[0])

    def violations(self, sol) -> list[str]:
        if not isinstance(sol, TimedPath):
            return [f"the solution must be a TimedPath, got {type(sol).__name__}"]
        t = np.asarray(sol.t_s, dtype=float)
        q = np.asarray(sol.q_mm, dtype=float)
        v = np.asarray(sol.v_mm_s, dtype=float)
        m = t.shape[0] if t.ndim == 1 else -1
        if m < 2 or q.shape != (m, 4) or v.shape != (m, 4):
            return [f"need t (m>=2,), q (m, 4), v (m, 4); got {t.shape}, {q.shape}, {v.shape}"]
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return ["the samples hold NaN or infinite values"]
        dt = np.diff(t)
        if np.any(dt <= 0):
            return [f"sample times must increase strictly (interval {int(np.argmin(dt))})"]
        out = []
        if abs(sol.duration_s - (t[-1] - t[0])) > 1e-9 * max(1.0, abs(sol.duration_s)):
            out.append(f"duration_s {sol.duration_s} differs from the samples' {t[-1] - t[0]}")
        w = self.waypoints
        if np.linalg.norm(q[0, :3] - w[0]) > TOL.position_mm or abs(q[0, 3]) > TOL.position_mm:
            out.append(f"does not start at the first waypoint: {q[0].tolist()}")
        if np.linalg.norm(q[-1, :3] - w[-1]) > TOL.position_mm or abs(q[-1, 3]) > TOL.position_mm:
            out.append(f"does not end at the last waypoint with the filament restored: {q[-1].tolist()}")
        if np.max(np.abs(v[0])) > TOL.rest_mm_s or np.max(np.abs(v[-1])) > TOL.rest_mm_s:
            out.append("does not start and end at rest")
        rt = 1.0 + self.limit_rtol
        vmax = self.vmax_mm_s.copy()
        amax = self.amax_mm_s2.copy()
        vmax[3] = min(vmax[3], self.e_speed_mm_s)
        amax[3] = min(amax[3], self.e_accel_mm_s2)
        dq = np.diff(q, axis=0)
        dv = np.diff(v, axis=0)
        names = "XYZE"
        for k in range(4):
            if np.max(np.abs(v[:, k])) > vmax[k] * rt + 1e-9 or \
                    np.max(np.abs(dq[:, k]) / dt) > vmax[k] * rt + 1e-9:
                out.append(f"{names[k]} velocity exceeds {vmax[k]:g} mm/s")
            if np.max(np.abs(dv[:, k]) / dt) > amax[k] * rt + 1e-6:
                i = int(np.argmax(np.abs(dv[:, k]) / dt))
                out.append(f"{names[k]} acceleration {abs(dv[i, k]) / dt[i]:.6g} exceeds {amax[k]:g} "
                           f"mm/s^2 at t = {t[i]:.6g} s")
        speed = np.linalg.norm(v[:, :3], axis=1)
        if self.path_vmax_mm_s is not None and np.max(speed) > self.path_vmax_mm_s * rt + 1e-9:
            out.append(f"path speed exceeds {self.path_vmax_mm_s:g} mm/s")
        if self.path_amax_mm_s2 is not None and \
                np.max(np.abs(np.diff(speed)) / dt) > self.path_amax_mm_s2 * rt + 1e-6:
            out.append(f"acceleration along the path exceeds {self.path_amax_mm_s2:g} mm/s^2")
        # constant acceleration between samples: the trapezoid rule must reproduce the positions
        err = np.linalg.norm(dq - 0.5 * (v[:-1] + v[1:]) * dt[:, None], axis=1)
        tol = 1e-3 + 1e-2 * np.linalg.norm(dq, axis=1)
        if np.any(err > tol):
            i = int(np.argmax(err - tol))
            out.append(f"velocities do not match the positions between samples {i} and {i + 1} "
                       f"(off by {err[i]:.3g} mm)")
        xyz = q[:, :3]
        dev = _point_polyline_distance(xyz, w)
        if np.max(dev) > self.deviation_mm + TOL.position_mm:
            out.append(f"leaves the polyline by {np.max(dev):.6g} mm (allowed {self.deviation_mm:g})")
        mid = 0.5 * (xyz[:-1] + xyz[1:])
        if mid.size and np.max(_point_polyline_distance(mid, w)) > 1.02 * self.deviation_mm + 1e-3:
            out.append("cuts a corner between samples")
        low = xyz[:, 2] < self._floor(xyz) - TOL.position_mm
        if np.any(low):
            i = int(np.argmax(low))
            out.append(f"dips below the safe height at sample {i} (z = {xyz[i, 2]:.6g} mm)")
        if self.retract_mm > 0:
            moving = (np.linalg.norm(dq[:, :3], axis=1) > TOL.position_mm)
            e_mid = 0.5 * (q[:-1, 3] + q[1:, 3])
            if np.any(moving & (np.abs(e_mid + self.retract_mm) > 1e-6)):
                out.append("moves in XYZ while the filament is not retracted")
        return out
