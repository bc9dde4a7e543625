"""Write a sequenced plate (:class:`hybridfab.additive.sequence.Schedule`) as G-code.

Per item of the schedule: the move into it (retract, lift, travel, lower, unretract: the
schedule's waypoints, each segment at its ``stop`` cruise speed, so no feed rate is above the
time-optimal profile of that segment), then the layer's paths, slowed by the schedule's cooling
factor where it has one. Object labels (M486 / EXCLUDE_OBJECT) wrap every part's own moves;
the moves between parts are outside any label (a cancelled part must not swallow them).
Comments mark every band, part and layer; the header carries the plan's numbers.
"""

from __future__ import annotations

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


def write_schedule(plate: Plate, schedule, machine: Machine, timer, *, flavor: str | None = None,
                   header: list[str] | None = None, label_objects: bool = True, travel=None,
                   min_print_speed_mm_s: float | None = None, band_names=None, shaped=None) -> str:
    """G-code text of ``plate`` printed in ``schedule`` order.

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
    em.define_objects([p.name for p in plate.parts])
    open_k = None
    band = None
    last_z = None
    for i, (k, j) in enumerate(schedule.sequence):
        part = plate.parts[k]
        lay = part.layers[j]
        paths, lead, tail = block_paths(lay)
        if schedule.band[i] != band:
            band = schedule.band[i]
            if schedule.strategy != "layer":
                em.comment(f"band {band + 1} of {max(schedule.band) + 1}")
        W = schedule.waypoints[i]
        if open_k is not None and open_k != k:
            em.end_object(open_k)
            open_k = None
        if W is not None:
            feeds = timer.feeds(W)
            _emit_move(em, W, feeds, bool(schedule.retract[i]), s.retract_mm, timer.retract_speed_mm_s,
                       None if shaped is None else shaped.get(i))
        zkey = round(lay.z_mm, 4)
        if zkey != last_z or open_k is None:
            em.layer_change(lay.z_mm, lay.height_mm)
            last_z = zkey
        if open_k is None:
            em.begin_object(k)
            open_k = k
        em.comment(f"part {part.name} layer {j + 1}/{len(part.layers)} z={fmt(lay.z_mm, 3)}")
        for line in lead:
            em.raw(line)
        f = schedule.factor.get((k, j))
        for p in paths:
            if f is not None and not p.is_travel:
                p = p.with_speed_factor(1.0 / f, v_min)
            em.path(p)
        for line in tail:
            em.raw(line)
    if open_k is not None:
        em.end_object(open_k)
    if not imported and em.retracted_mm <= 1e-9 and s.retract_mm > 0 and np.all(np.isfinite(em.pos)):
        em.move(em.pos, -s.retract_mm, timer.retract_speed_mm_s)
    # an imported end code may move E in absolute terms: give it the register it expects
    em.end_code(plate.end_lines if imported else None,
                e_register=plate.end_e_register if imported else None)
    return em.text()
