"""5-axis carving G-code in the RS274/NGC dialect LinuxCNC reads.

G21 (mm), G90 (absolute), inverse-time feed G93 with an F word on every feed move (with the
rotary axes turning, units-per-minute F would not give the intended tool-tip speed; G94 can be
chosen), the rotary words named by the machine profile (e.g. B for theta_y and C for theta_z,
in degrees), no A/U/V/W words, no line numbers (the streamer adds them), no printer-only codes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: kinds of toolpath points; the move *into* a point is a rapid for the air kinds
RAPID_KINDS = ("clear", "approach", "retract")
FEED_KINDS = ("plunge", "carve")
KINDS = RAPID_KINDS + FEED_KINDS


@dataclass(frozen=True)
class GcodeSettings:
    rotary_axes: tuple = ("B", "C")        # words for (theta_y, theta_z)
    feed_mode: str = "inverse_time"        # "inverse_time" (G93) or "units_per_minute" (G94)
    feed_carve_mm_min: float = 600.0
    feed_plunge_mm_min: float = 200.0
    spindle_rpm: float = 12000.0
    c_modulo: bool = False
    min_move_mm: float = 1e-4              # shorter feed moves get this length for the F word


def _fmt(x: float, digits: int = 4) -> str:
    s = f"{x:.{digits}f}"
    s = s.rstrip("0").rstrip(".") if "." in s else s
    return "0" if s in ("-0", "") else s


def write_gcode(joints: np.ndarray, tip: np.ndarray, kinds: list, settings: GcodeSettings,
                header: list | None = None) -> str:
    """G-code text for a toolpath.

    joints : (n, 5) X, Y, Z mm, theta_z, theta_y rad (from :func:`kinematics.ik_path`);
    tip : (n, 3) tool-tip targets in the machine frame (for feed-move lengths); kinds : (n,)
    one of :data:`KINDS` -- how the tool moves *into* each point.
    """
    if settings.feed_mode not in ("inverse_time", "units_per_minute"):
        raise ValueError(f"unknown feed mode {settings.feed_mode!r}")
    for w in settings.rotary_axes:
        if w.upper() in ("A", "U", "V", "W") or w.upper() in ("X", "Y", "Z"):
            raise ValueError(f"rotary word {w!r} is not allowed (use B and C)")
    b_word, c_word = (w.upper() for w in settings.rotary_axes)
    inverse = settings.feed_mode == "inverse_time"
    # an RS274 comment runs to the first ")" and may not hold "(" (LinuxCNC: "Nested comment found")
    lines = [f"({h.replace('(', '[').replace(')', ']')})" for h in (header or [])]
    lines += ["G21 (millimetres)", "G90 (absolute)", "G17",
              "G93 (inverse-time feed: F = 1 / minutes per move)" if inverse else "G94 (units per minute)",
              f"M3 S{_fmt(settings.spindle_rpm, 0)}"]
    c_deg = np.degrees(joints[:, 3])
    if settings.c_modulo:
        c_deg = np.mod(c_deg, 360.0)
    b_deg = np.degrees(joints[:, 4])
    step = np.r_[0.0, np.linalg.norm(np.diff(tip, axis=0), axis=1)]
    for i, kind in enumerate(kinds):
        x, y, z = joints[i, :3]
        words = (f"X{_fmt(x, 5)} Y{_fmt(y, 5)} Z{_fmt(z, 5)} {b_word}{_fmt(b_deg[i], 5)} "
                 f"{c_word}{_fmt(c_deg[i], 5)}")
        if kind in RAPID_KINDS or i == 0:
            lines.append(f"G0 {words}")
            continue
        feed = settings.feed_plunge_mm_min if kind == "plunge" else settings.feed_carve_mm_min
        if inverse:
            f_word = feed / max(step[i], settings.min_move_mm)
            lines.append(f"G1 {words} F{_fmt(f_word, 3)}")
        else:
            lines.append(f"G1 {words} F{_fmt(feed, 1)}")
    lines += ["M5", "G94", "M2", ""]
    return "\n".join(lines)


def move_time_min(tip: np.ndarray, kinds: list, settings: GcodeSettings, travel_mm_min: float) -> float:
    """Approximate run time (minutes): feed moves at their feed, rapids at ``travel_mm_min``."""
    step = np.r_[0.0, np.linalg.norm(np.diff(tip, axis=0), axis=1)]
    t = 0.0
    for s, k in zip(step, kinds):
        f = travel_mm_min if k in RAPID_KINDS else (
            settings.feed_plunge_mm_min if k == "plunge" else settings.feed_carve_mm_min)
        t += s / f
    return float(t) if math.isfinite(t) else float("nan")
