"""Write a sequenced plate (:class:`hybridfab.additive.sequence.Schedule`) as G-code.

Per item of the schedule: the move into it (retract, lift, travel, lower, unretract: the
schedule's waypoints, each segment at its ``stop`` cruise speed, so no feed rate is above the
time-optimal profile of that segment), then the layer's paths, slowed by the schedule's cooling
factor where it has one. Comments mark every band, part and layer; the header carries the
plan's numbers.

Object labels (PrusaSlicer's ``; printing object`` comments, and M486 or Klipper's
``EXCLUDE_OBJECT_*`` after the flavour) make every block of a part self-contained, so that a
cancel-object tool can drop any set of parts and leave E and Z valid for the rest: the
retract and the lift at the end of a block lie inside its label; the travel into the next
block, which starts with a Z-only move to its safe height (so that it lifts wherever the
nozzle was left), the lowering and the de-retract lie inside the next block's label.
``hybridfab.gcode.exclude`` checks that property by removing parts and verifying the rest.
"""

from __future__ import annotations

import functools
import re

import numpy as np

from hybridfab.gcode.writer import GCodeEmitter, emitter_for, fmt
from hybridfab.machine import Machine
from hybridfab.toolpath import Plate, block_paths


def _emit_move(em: GCodeEmitter, W: np.ndarray, feeds: np.ndarray, retract: bool, retract_mm: float,
               retract_speed: float, transitions=None) -> None:
    if not np.all(np.isfinite(em.pos)):
        em.travel_to(W[-1])
        return
    if retract and retract_mm > 0 and em.retracted_mm <= 1e-9:
        em.move(em.pos, -retract_mm, retract_speed)
    if transitions is not None:
        for xyz, f in transitions:
            em.move(xyz, 0.0, f)
    else:
        for w, f in zip(W[1:], feeds):
            if np.linalg.norm(w - em.pos) > 1e-9:
                em.move(w, 0.0, float(f))
    if em.retracted_mm > 1e-9:
        em.move(em.pos, em.retracted_mm, retract_speed)


_STATE = re.compile(r"^(M104|M109|M140|M190|M106|M107)(?![0-9])(.*)$", re.I)


def _apply_state(state: dict, line: str) -> None:
    """Update {"hotend", "bed", "fan"} by one G-code line (single extruder: a T word is ignored
    only when it names tool 0)."""
    code = line.split(";", 1)[0].strip()
    m = _STATE.match(code)
    if not m:
        return
    cmd, rest = m.group(1).upper(), m.group(2)
    tool = re.search(r"\bT(\d+)", rest, re.I)
    if tool and int(tool.group(1)) != 0:
        return
    s = re.search(r"\bS(-?[0-9.]+)", rest, re.I)
    if cmd == "M107":
        state["fan"] = 0.0
    elif cmd == "M106":
        state["fan"] = float(s.group(1)) if s else 255.0
    elif s:
        state["hotend" if cmd in ("M104", "M109") else "bed"] = float(s.group(1))


def slicer_states(plate: Plate) -> dict | None:
    """{id(layer): {"hotend", "bed", "fan"}} in effect when each block starts in the file's own
    order (an imported plate), or None without one. Re-ordered blocks get this state back: a
    slicer sets its first-layer temperatures once, at the start, and the others at layer 2."""
    if not plate.sequence or not plate.start_lines:
        return None
    state: dict = {}
    for line in plate.start_lines:
        _apply_state(state, line)
    out = {}
    for k, j in plate.sequence:
        lay = plate.parts[k].layers[j]
        out[id(lay)] = dict(state)
        for path in lay.paths():
            for line in path.before:
                _apply_state(state, line)
    return out


def _restore_state(em: GCodeEmitter, cur: dict, target: dict) -> None:
    """Commands that take the machine from ``cur`` to ``target`` (waiting only when heating)."""
    if "hotend" in target and cur.get("hotend") != target["hotend"]:
        t = target["hotend"]
        wait = cur.get("hotend") is not None and t > cur["hotend"]
        em.raw(f"{'M109' if wait else 'M104'} S{fmt(t, 1)} ; this layer's temperature in the slicer's file")
    if "bed" in target and cur.get("bed") != target["bed"]:
        b = target["bed"]
        wait = cur.get("bed") is not None and b > cur["bed"]
        em.raw(f"{'M190' if wait else 'M140'} S{fmt(b, 1)} ; this layer's bed temperature in the slicer's file")
    if "fan" in target and cur.get("fan") != target["fan"]:
        f = target["fan"]
        em.raw("M107 ; this layer's fan in the slicer's file" if f <= 0 else
               f"M106 S{fmt(f, 1)} ; this layer's fan in the slicer's file")


class _Labels:
    """The open object label and the last layer mark written."""

    def __init__(self, em: GCodeEmitter):
        self.em = em
        self.open_k: int | None = None
        self.last_z: float | None = None

    def close(self) -> None:
        if self.open_k is not None:
            self.em.end_object(self.open_k)
            self.open_k = None

    def open(self, k: int, lay) -> None:
        self.em.layer_change(lay.z_mm, lay.height_mm)
        self.last_z = round(lay.z_mm, 4)
        self.em.begin_object(k)
        self.open_k = k


def _leave_count(W: np.ndarray) -> int:
    """Number of leading waypoints straight above the first: the lift off the finished block."""
    n = 1
    while n < len(W) and np.allclose(W[n, :2], W[0, :2], atol=1e-9):
        n += 1
    return n


def _emit_switch(em: GCodeEmitter, W: np.ndarray, feeds: np.ndarray, retract: bool, retract_mm: float,
                 retract_speed: float, close, open_, transitions=None) -> None:
    """The move from one block to the next, split at the labels: retract and lift inside the
    block being left (``close()`` ends its label), travel, lower and de-retract inside the next
    (``open_()`` starts it); a shaped (toppra) move goes whole into the next block."""
    if not np.all(np.isfinite(em.pos)):
        close()
        open_()
        em.travel_to(W[-1])
        return
    if retract and retract_mm > 0 and em.retracted_mm <= 1e-9:
        em.move(em.pos, -retract_mm, retract_speed)
    n = 1 if transitions is not None else _leave_count(W)
    for w, f in zip(W[1:n], feeds[:n - 1]):
        if np.linalg.norm(w - em.pos) > 1e-9:
            em.move(w, 0.0, float(f))
    close()
    open_()
    # Z first, on its own: right wherever the previous kept block left the nozzle
    z_feed = float(feeds[0]) if n > 1 else float(min(feeds)) if len(feeds) else None
    em.raw(f"G1 Z{fmt(W[n - 1][2], 3)}" + (f" F{fmt(z_feed * 60.0, 3)}" if z_feed else ""))
    em.pos[2] = float(W[n - 1][2])
    em.feed_mm_s = z_feed if z_feed else em.feed_mm_s
    if transitions is not None:
        for xyz, f in transitions:
            em.move(xyz, 0.0, f)
    else:
        for w, f in zip(W[n:], feeds[n - 1:]):
            if np.linalg.norm(w - em.pos) > 1e-9:
                em.move(w, 0.0, float(f))
    if em.retracted_mm > 1e-9:
        em.move(em.pos, em.retracted_mm, retract_speed)


def _all_feeds(timer, waypoints) -> dict:
    """{item: timer.feeds(W)} for every item with a move, the moves of one shape in one batch."""
    out: dict = {}
    by_shape: dict = {}
    for i, W in enumerate(waypoints):
        if W is not None:
            by_shape.setdefault(np.shape(W), []).append(i)
    for idx in by_shape.values():
        f = timer.feeds(np.stack([waypoints[i] for i in idx]))
        out.update(zip(idx, f))
    return out


def write_schedule(plate: Plate, schedule, machine: Machine, timer, *, flavor: str | None = None,
                   header: list[str] | None = None, label_objects: bool = True, travel=None,
                   min_print_speed_mm_s: float | None = None, band_names=None, shaped=None,
                   states: dict | None = None) -> str:
    """G-code text of ``plate`` printed in ``schedule`` order.

    states : :func:`slicer_states` of the plate in its file order: each block starts with the
        temperatures and fan the slicer's file had there

    timer : :class:`hybridfab.additive.transitions.MoveTimer` (feed rates of the moves)
    shaped : {item index: [(xyz, feed), ...]} moves replaced by a time-parametrised path (toppra)
    """
    em = emitter_for(machine, flavor, relative_e=plate.relative_e, travel=travel, label_objects=label_objects)
    em.auto_retract = not plate.explicit_travels
    v_min = machine.cooling.min_print_speed_mm_s if min_print_speed_mm_s is None else min_print_speed_mm_s
    s = timer.settings
    em.header(header or [])
    imported = bool(plate.start_lines)
    if not imported:
        em.modes()
    em.start_code(plate.start_lines if imported else None, plate.start_position if imported else None)
    em.define_objects([p.name for p in plate.parts],
                      [p.footprint() for p in plate.parts] if em.wants_footprints else None)
    labels = _Labels(em)
    cur_state: dict = {}
    for line in plate.start_lines if states is not None else ():
        _apply_state(cur_state, line)
    band = None
    feeds = _all_feeds(timer, schedule.waypoints)
    for i, (k, j) in enumerate(schedule.sequence):
        part = plate.parts[k]
        lay = part.layers[j]
        paths, lead, tail = block_paths(lay)
        if schedule.band[i] != band:
            band = schedule.band[i]
            if schedule.strategy != "layer":
                em.comment(f"band {band + 1} of {max(schedule.band) + 1}")
        W = schedule.waypoints[i]
        zkey = round(lay.z_mm, 4)
        if W is not None and labels.open_k != k:
            _emit_switch(em, W, feeds[i], bool(schedule.retract[i]), s.retract_mm,
                         timer.retract_speed_mm_s, labels.close, functools.partial(labels.open, k, lay),
                         None if shaped is None else shaped.get(i))
        else:
            if labels.open_k != k:
                labels.close()
                labels.open(k, lay)
            elif zkey != labels.last_z:
                # PrusaSlicer writes ;LAYER_CHANGE before the move to the new layer's Z (its
                # viewer starts the layer there)
                em.layer_change(lay.z_mm, lay.height_mm)
                labels.last_z = zkey
            if W is not None:
                _emit_move(em, W, feeds[i], bool(schedule.retract[i]), s.retract_mm,
                           timer.retract_speed_mm_s, None if shaped is None else shaped.get(i))
        em.comment(f"part {part.name} layer {j + 1}/{len(part.layers)} z={fmt(lay.z_mm, 3)}")
        if states is not None and id(lay) in states:
            _restore_state(em, cur_state, states[id(lay)])
            cur_state = dict(states[id(lay)])
            for path in lay.paths():
                for line in path.before:
                    _apply_state(cur_state, line)
        for line in lead:
            em.raw(line)
        f = schedule.factor.get((k, j))
        for p in paths:
            if f is not None and not p.is_travel:
                p = p.with_speed_factor(1.0 / f, v_min)
            em.path(p)
        for line in tail:
            em.raw(line)
    labels.close()
    if not imported and em.retracted_mm <= 1e-9 and s.retract_mm > 0 and np.all(np.isfinite(em.pos)):
        em.move(em.pos, -s.retract_mm, timer.retract_speed_mm_s)
    # an imported end code may move E in absolute terms: give it the register it expects
    em.end_code(plate.end_lines if imported else None,
                e_register=plate.end_e_register if imported else None)
    return em.text()
