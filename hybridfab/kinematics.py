"""Kinematics of the 5-axis subtractive head (thesis §4.3, eq. 4-18..4-22) and the frame
transform from the additive (print) frame to the subtractive one.

Joints ``q = (X, Y, Z, theta_z, theta_y)``: linear axes, then a rotation about Z (theta_z, the
profile's second rotary word, e.g. C), then about Y (theta_y, the first word, e.g. B), then the
tool-tip offset ``d`` (profile ``tool_offset_mm``, in the head frame after the rotations)::

    T = Trans(X, Y, Z) . Rz(theta_z) . Ry(theta_y) . Trans(d)
    tip  = (X, Y, Z) + Rz Ry d
    axis = Rz Ry e_z = (cos tz sin ty, sin tz sin ty, cos ty)      (tip -> spindle)

Inverse, for a tip ``p`` and a unit tool axis ``a`` (the outward surface normal):
``theta_y = atan2(sqrt(ax^2 + ay^2), az)``, ``theta_z = atan2(ay, ax)``, or the other branch
``(-theta_y, theta_z + pi)``; the branch and the multiple of 2 pi closest to the previous point
are chosen. With the tool vertical theta_z is undefined and is held. Along a path, stretches
where theta_z would turn faster than ``max_rate_deg_mm`` (passing near the pole: a 180 deg flip
of theta_z there moves the gantry by twice the Y offset while the tip stands still) are replaced
by a look-ahead ramp: theta_z linear in path length between the values before and after the
stretch, theta_y the best tilt for that theta_z (the tool axis error stays below the tilt, i.e.
a few degrees, and is reported).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybridfab.errors import UserError

#: below this horizontal component of the tool axis the tool is vertical (theta_z free)
POLE_EPS = 1e-9


@dataclass(frozen=True)
class HeadGeometry:
    """What the kinematics need from the machine profile.

    offset_mm : (3,) tool-tip offset d in the head frame
    tilt_max_rad : |theta_y| limit
    c_min_rad, c_max_rad : theta_z travel (unwound), ignored when ``c_modulo``
    joint_min_mm, joint_max_mm : (3,) travel of the X, Y, Z axes
    """

    offset_mm: tuple = (0.0, 100.0, 120.0)
    tilt_max_rad: float = math.pi / 2
    c_min_rad: float = -math.inf
    c_max_rad: float = math.inf
    c_modulo: bool = False
    joint_min_mm: tuple = (-math.inf, -math.inf, -math.inf)
    joint_max_mm: tuple = (math.inf, math.inf, math.inf)

    @classmethod
    def from_machine(cls, machine) -> HeadGeometry:
        """From a :class:`hybridfab.machine.Machine`. The X/Y/Z travel defaults to the tip's
        soft limits shifted by the tool offset at the home orientation (theta = 0)."""
        sub = machine.subtractive
        if sub is None:
            raise UserError(f"machine {machine.name!r} has no [subtractive] head; use a profile "
                            f"with one, such as hybrid-gantry")
        d = np.asarray(sub.tool_offset_mm, float)
        lim = np.asarray(machine.limits, float)
        jmin = np.asarray(sub.joint_min_mm, float) if sub.joint_min_mm is not None else lim[:, 0] - d
        jmax = np.asarray(sub.joint_max_mm, float) if sub.joint_max_mm is not None else lim[:, 1] - d
        return cls(tuple(d), math.radians(sub.tilt_max_deg), math.radians(sub.c_min_deg),
                   math.radians(sub.c_max_deg), bool(sub.c_modulo), tuple(jmin), tuple(jmax))


def rotation(theta_z, theta_y) -> np.ndarray:
    """Rz(theta_z) Ry(theta_y), (n, 3, 3) for arrays of angles in radians."""
    tz = np.atleast_1d(np.asarray(theta_z, float))
    ty = np.atleast_1d(np.asarray(theta_y, float))
    cz, sz, cy, sy = np.cos(tz), np.sin(tz), np.cos(ty), np.sin(ty)
    zero = np.zeros_like(cz)
    return np.stack([np.stack([cz * cy, -sz, cz * sy], -1),
                     np.stack([sz * cy, cz, sz * sy], -1),
                     np.stack([-sy, zero, cy], -1)], -2)


def fk(joints, offset_mm) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics. joints : (n, 5) (X, Y, Z mm, theta_z, theta_y rad) -> (tip (n, 3) mm,
    tool axis (n, 3) unit)."""
    q = np.atleast_2d(np.asarray(joints, float))
    R = rotation(q[:, 3], q[:, 4])
    tip = q[:, :3] + R @ np.asarray(offset_mm, float)
    return tip, R[:, :, 2]


def _unwrap_to(angle, ref):
    return angle + 2 * np.pi * np.round((ref - angle) / (2 * np.pi))


def ik(tip, axis, offset_mm, prev=(0.0, 0.0)) -> np.ndarray:
    """Inverse kinematics, vectorised over points, each solved independently against ``prev``.

    tip : (n, 3) mm; axis : (n, 3) tool axes (normalised here); prev : (2,) or (n, 2)
    (theta_z, theta_y) rad -- the branch and 2 pi multiple closest to it are chosen; a vertical
    tool keeps prev's theta_z. Returns joints (n, 5).
    """
    p = np.atleast_2d(np.asarray(tip, float))
    a = np.atleast_2d(np.asarray(axis, float))
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    prev = np.broadcast_to(np.asarray(prev, float), (len(p), 2))
    rho = np.hypot(a[:, 0], a[:, 1])
    ty_a = np.arctan2(rho, a[:, 2])
    tz_a = np.arctan2(a[:, 1], a[:, 0])
    za = _unwrap_to(tz_a, prev[:, 0])
    zb = _unwrap_to(tz_a + np.pi, prev[:, 0])
    cost_a = np.abs(za - prev[:, 0]) + np.abs(ty_a - prev[:, 1])
    cost_b = np.abs(zb - prev[:, 0]) + np.abs(-ty_a - prev[:, 1])
    use_b = cost_b < cost_a
    tz = np.where(use_b, zb, za)
    ty = np.where(use_b, -ty_a, ty_a)
    pole = rho <= POLE_EPS
    tz = np.where(pole, prev[:, 0], tz)
    ty = np.where(pole, np.arctan2(0.0, a[:, 2]), ty)
    xyz = p - rotation(tz, ty) @ np.asarray(offset_mm, float)
    return np.c_[xyz, tz, ty]


def _ik_angles_sequential(axis: np.ndarray, start=(0.0, 0.0)) -> np.ndarray:
    """Point-by-point continuity: (n, 2) (theta_z, theta_y), each closest to the one before."""
    out = np.empty((len(axis), 2))
    pz, py = start
    two_pi = 2 * math.pi
    for i, (ax, ay, az) in enumerate(axis.tolist()):
        rho = math.hypot(ax, ay)
        if rho <= POLE_EPS:
            pz, py = pz, math.atan2(0.0, az)
        else:
            ty = math.atan2(rho, az)
            tz = math.atan2(ay, ax)
            za = tz + two_pi * round((pz - tz) / two_pi)
            zb = tz + math.pi + two_pi * round((pz - tz - math.pi) / two_pi)
            if abs(zb - pz) + abs(-ty - py) < abs(za - pz) + abs(ty - py):
                pz, py = zb, -ty
            else:
                pz, py = za, ty
        out[i] = (pz, py)
    return out


@dataclass(frozen=True)
class IKPath:
    """Joints along a path. joints : (n, 5); axis_error_deg : (n,) angle between the tool axis
    the joints give and the requested one (non-zero only inside pole ramps); ramps : index
    ranges where theta_z was ramped."""

    joints: np.ndarray
    axis_error_deg: np.ndarray
    ramps: list


def ik_path(tip, axis, offset_mm, *, start=(0.0, 0.0), pole_deg: float = 2.0,
            ramp_deg: float = 5.0, max_rate_deg_mm: float = 5.0) -> IKPath:
    """IK along a path with continuity, pole hold and look-ahead theta_z ramps (module doc).

    tip, axis : (n, 3); start : (theta_z, theta_y) before the first point, rad; pole_deg : tool
    axes within this of vertical are always ramped/held; ramp_deg : a ramp may extend only over
    tool axes within this of vertical (so the axis error stays below it; farther out theta_z
    follows the normal exactly, as fast as the normal requires); max_rate_deg_mm : inside that
    cone theta_z may not turn faster than this per mm of tip path.
    """
    p = np.atleast_2d(np.asarray(tip, float))
    a = np.atleast_2d(np.asarray(axis, float))
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    n = len(p)
    ang = _ik_angles_sequential(a, start)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    rate = math.radians(max_rate_deg_mm)
    tilt = np.arccos(np.clip(a[:, 2], -1, 1))
    mask = tilt < math.radians(pole_deg)
    cone = tilt < math.radians(max(ramp_deg, pole_deg))
    if n > 1:
        fast = np.abs(np.diff(ang[:, 0])) > rate * np.maximum(np.diff(s), 1e-9) + 1e-12
        mask[:-1] |= fast & cone[:-1]
        mask[1:] |= fast & cone[1:]

    def turn(lo: int, hi: int) -> float:
        # the other branch (theta_z + pi, -theta_y) is as good: only theta_z mod pi matters
        d = (ang[hi, 0] - ang[lo, 0]) % math.pi
        return min(d, math.pi - d)

    ramps = []
    i, floor = 0, -1
    while i < n:
        if not mask[i]:
            i += 1
            continue
        lo, hi = i - 1, i
        while hi < n and mask[hi]:
            hi += 1
        # look ahead: lengthen the ramp until theta_z may turn slowly enough across it
        while 0 <= lo and hi < n and turn(lo, hi) > rate * (s[hi] - s[lo]) + 1e-12:
            grown = False
            if lo - 1 >= max(floor, 0) and cone[lo]:
                lo -= 1
                grown = True
            if hi < n - 1 and cone[hi]:
                hi += 1
                grown = True
                while hi < n - 1 and mask[hi]:
                    hi += 1
            if not grown:
                break
        i0, i1 = lo + 1, hi - 1
        if lo < 0 and hi >= n:
            z = np.full(i1 - i0 + 1, float(start[0]))
        elif lo < 0:
            z = np.full(i1 - i0 + 1, ang[hi, 0])
        elif hi >= n:
            z = np.full(i1 - i0 + 1, ang[lo, 0])
        else:
            k = int(round((ang[lo, 0] - ang[hi, 0]) / math.pi))
            ang[hi:, 0] += k * math.pi
            if k % 2:
                ang[hi:, 1] *= -1.0  # the equivalent branch; continuity after it is unchanged
            span = s[hi] - s[lo]
            f = (s[i0:i1 + 1] - s[lo]) / span if span > 0 else np.linspace(0, 1, i1 - i0 + 3)[1:-1]
            z = ang[lo, 0] + f * (ang[hi, 0] - ang[lo, 0])
        seg = a[i0:i1 + 1]
        ang[i0:i1 + 1, 0] = z
        ang[i0:i1 + 1, 1] = np.arctan2(seg[:, 0] * np.cos(z) + seg[:, 1] * np.sin(z), seg[:, 2])
        ramps.append((int(i0), int(i1)))
        mask[i0:i1 + 1] = False
        floor = hi
        i = hi
    tz, ty = ang[:, 0], ang[:, 1]
    R = rotation(tz, ty)
    xyz = p - R @ np.asarray(offset_mm, float)
    got = R[:, :, 2]
    # atan2(|a x b|, a.b): arccos near 1 would read 1e-6 deg of pure rounding
    err = np.degrees(np.arctan2(np.linalg.norm(np.cross(got, a), axis=1), np.sum(got * a, axis=1)))
    return IKPath(np.c_[xyz, tz, ty], err, ramps)


def wrap_c(theta_z_rad: np.ndarray) -> np.ndarray:
    """theta_z wrapped to [0, 2 pi) for controllers whose C axis wraps (modulo axis)."""
    return np.mod(theta_z_rad, 2 * np.pi)


def check_limits(joints: np.ndarray, head: HeadGeometry, names=("X", "Y", "Z", "C", "B"),
                 tip: np.ndarray | None = None) -> None:
    """Raise UserError naming the first point outside the axis travel or the tilt range."""
    q = np.atleast_2d(joints)
    lo = np.asarray(head.joint_min_mm, float)
    hi = np.asarray(head.joint_max_mm, float)
    bad = np.zeros((len(q), 5), bool)
    bad[:, :3] = (q[:, :3] < lo - 1e-9) | (q[:, :3] > hi + 1e-9)
    if not head.c_modulo:
        bad[:, 3] = (q[:, 3] < head.c_min_rad - 1e-12) | (q[:, 3] > head.c_max_rad + 1e-12)
    bad[:, 4] = np.abs(q[:, 4]) > head.tilt_max_rad + 1e-12
    rows = np.flatnonzero(bad.any(axis=1))
    if rows.size == 0:
        return
    i = int(rows[0])
    k = int(np.flatnonzero(bad[i])[0])
    where = f"path point {i}" + (f" (tip {np.round(tip[i], 3).tolist()} mm)" if tip is not None else "")
    if k < 3:
        side = "below" if q[i, k] < lo[k] else "above"
        lim = lo[k] if side == "below" else hi[k]
        raise UserError(f"{where}: axis {names[k]} = {q[i, k]:.3f} mm is {side} its travel limit "
                        f"{lim:.3f} mm; move the part or the logo")
    if k == 3:
        raise UserError(f"{where}: rotary {names[3]} = {math.degrees(q[i, 3]):.2f} deg is outside "
                        f"[{math.degrees(head.c_min_rad):.1f}, {math.degrees(head.c_max_rad):.1f}] deg; "
                        f"set c_modulo for a wrapping axis")
    raise UserError(f"{where}: tilt {names[4]} = {math.degrees(q[i, 4]):.2f} deg exceeds the head's "
                    f"tilt range {math.degrees(head.tilt_max_rad):.1f} deg")


def rigid_pose(pose=None) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) of a rigid 4x4 part pose (identity when None); a UserError otherwise."""
    P = np.eye(4) if pose is None else np.asarray(pose, float)
    if P.shape != (4, 4):
        raise UserError(f"the part pose must be a 4x4 matrix, got shape {P.shape}")
    R = P[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise UserError("the part pose is not a rigid transform (rotation + translation)")
    return R, P[:3, 3]


def to_machine_frame(points, normals, pose=None, frame_offset_mm=(0.0, 0.0, 0.0)):
    """Part frame -> subtractive machine frame: ``frame_offset + pose . p``.

    points, normals : (n, 3); pose : (4, 4) rigid transform of the part on the bed (from the
    print layout; identity when None); frame_offset_mm : (3,) the subtractive frame's origin
    relative to the additive one (profile). Returns (points, normals) in the machine frame.
    """
    R, t = rigid_pose(pose)
    pts = np.asarray(points, float) @ R.T + t + np.asarray(frame_offset_mm, float)
    nrm = np.asarray(normals, float) @ R.T
    return pts, nrm
