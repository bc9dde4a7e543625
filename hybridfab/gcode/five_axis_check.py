"""Checks of a 5-axis RS274/NGC program (hybridfab's ``carve.gcode``) against the machine.

In such a program X/Y/Z are the joints of the subtractive head's carriage (not the tool tip),
and the rotary words (``[subtractive] rotary_axes``, B = theta_y and C = theta_z by default)
turn the head. The checks: every joint inside its travel (``[subtractive] joint_min_mm`` /
``joint_max_mm``, by default the tip's soft limits shifted by the tool offset), the tilt inside
``tilt_max_deg``, theta_z inside ``c_min_deg..c_max_deg`` unless the axis wraps, and no rotary
word the head does not have. Given the placed parts (``--parts plan.json``), the head's bodies
(tool, holder, spindle) are checked against them as well (:mod:`hybridfab.gcode.head_collision`).
"""

from __future__ import annotations

import math

import numpy as np

from hybridfab.errors import UserError
from hybridfab.gcode.moves import Kind, ParsedGCode

#: the verdict's note on what a 5-axis check covers
SCOPE_NOTE = "5-axis program: X/Y/Z and the rotary axes checked against the subtractive head's travel"
#: ... and when no placed parts were given
NO_PARTS_NOTE = ("the head (tool, holder, spindle) is NOT checked for collisions with parts: give --parts "
                 "layout.json or plan.json with the placed meshes")


def head_collision_violations(parsed: ParsedGCode, machine, placed, violation, depth_mm=None):
    """(violations, note): the head's bodies against the placed parts (``placed``: a list of
    :class:`hybridfab.gcode.head_collision.PlacedMesh`), ``violation(line, "head_collision", msg)``
    per (line, body, part)."""
    from hybridfab.gcode.head_collision import check_program

    res = check_program(parsed, machine, placed, depth_mm=depth_mm)
    return [violation(c.line, "head_collision", c.message()) for c in res.contacts], res.note


def head_limit_violations(parsed: ParsedGCode, machine, max_violations: int, violation) -> list:
    """The travel violations of a 5-axis program, ``violation(line, kind, message)`` each.

    A UserError when the machine has no subtractive head: such a program cannot be checked
    against a printer's soft limits (its X/Y/Z are not the tool tip).
    """
    from hybridfab.kinematics import HeadGeometry

    if machine.subtractive is None:
        raise UserError(f"a 5-axis program (rotary axes or G93 inverse-time feeds), but machine {machine.name!r} "
                        f"has no [subtractive] head to check it against; give --machine with one, such as "
                        f"hybrid-gantry")
    head = HeadGeometry.from_machine(machine)
    m = parsed.moves
    rot = parsed.rotary_deg
    motion = np.flatnonzero(m.kind != Kind.OTHER)
    out: list = []
    lo, hi = np.asarray(head.joint_min_mm, float), np.asarray(head.joint_max_mm, float)
    for axis, name in enumerate("XYZ"):
        v = m.end[motion, axis]
        bad = motion[(v < lo[axis] - 1e-6) | (v > hi[axis] + 1e-6)]
        for r in bad[:max_violations]:
            out.append(violation(int(m.line[r]), "soft_limit",
                                 f"{name}={m.end[r, axis]:.3f} outside the subtractive head's {name} travel "
                                 f"[{lo[axis]:g}, {hi[axis]:g}] mm"))
    b_word, c_word = machine.subtractive.rotary_axes
    cols = {ax: k for k, ax in enumerate("ABC")}
    for ax, k in cols.items():
        if ax in (b_word, c_word):
            continue
        bad = motion[rot[motion, k] != 0]
        for r in bad[:max_violations]:
            out.append(violation(int(m.line[r]), "soft_limit",
                                 f"rotary axis {ax}={rot[r, k]:g} deg: the head has only {b_word} and {c_word}"))
    tilt = math.degrees(head.tilt_max_rad)
    if b_word in cols:
        b = rot[motion, cols[b_word]]
        for r in motion[np.abs(b) > tilt + 1e-9][:max_violations]:
            out.append(violation(int(m.line[r]), "soft_limit",
                                 f"tilt {b_word}={rot[r, cols[b_word]]:.3f} deg outside the head's "
                                 f"+-{tilt:g} deg"))
    if c_word in cols and not head.c_modulo:
        c0, c1 = math.degrees(head.c_min_rad), math.degrees(head.c_max_rad)
        c = rot[motion, cols[c_word]]
        for r in motion[(c < c0 - 1e-9) | (c > c1 + 1e-9)][:max_violations]:
            out.append(violation(int(m.line[r]), "soft_limit",
                                 f"{c_word}={rot[r, cols[c_word]]:.3f} deg outside the head's travel "
                                 f"[{c0:g}, {c1:g}] deg"))
    return out
