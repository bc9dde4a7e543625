"""Transition instances for studies: random lift-travel-lower moves on a machine profile.

JSON file format: ``{"waypoints": [[x, y, z], ...], "vmax_mm_s": [4], "amax_mm_s2": [4], ...}``
(any :class:`~formulations.transition.TransitionProblem` field).
"""

from __future__ import annotations

import json

import numpy as np

from hybridfab.benchmarks.harness import Instance
from hybridfab.benchmarks.study.generators import file_loader, generator
from hybridfab.errors import UserError


@generator("transition", "random_transition")
def random_transition(seed: int, machine: str = "desktop", min_travel_mm: float = 10.0,
                      max_travel_mm: float = 200.0, max_height_mm: float = 60.0, lift_mm: float = 2.0,
                      n_via: int = 0, deviation_mm: float = 0.0, retract_mm: float = 0.8) -> Instance:
    """From a random printed point to another: retract, lift above both, travel (n_via corners), lower."""
    from hybridfab.additive.transitions import transition_problem
    from hybridfab.machine import load_machine

    if not (0 < min_travel_mm <= max_travel_mm):
        raise UserError(f"need 0 < min_travel_mm <= max_travel_mm, got {min_travel_mm}, {max_travel_mm}")
    if n_via < 0:
        raise UserError(f"n_via must be >= 0, got {n_via}")
    m = load_machine(machine)
    rng = np.random.default_rng(seed)
    bed = np.array([m.bed.x_mm, m.bed.y_mm], dtype=float)
    start_xy = rng.uniform(0.1, 0.9, 2) * bed
    dist = rng.uniform(min_travel_mm, max_travel_mm)
    ang = rng.uniform(0, 2 * np.pi)
    end_xy = np.clip(start_xy + dist * np.array([np.cos(ang), np.sin(ang)]), 0.0, bed)
    z0, z1 = rng.uniform(0.2, max_height_mm, 2)
    z_safe = float(max(z0, z1) + lift_mm)
    via = None
    if n_via:
        t = np.sort(rng.uniform(0.2, 0.8, n_via))
        side = rng.normal(0.0, 0.15 * dist, n_via)
        d = end_xy - start_xy
        normal = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
        via = np.clip(start_xy + t[:, None] * d + side[:, None] * normal, 0.0, bed)
    p = transition_problem(m, np.r_[start_xy, z0], np.r_[end_xy, z1], z_safe, via=via,
                           deviation_mm=deviation_mm, retract_mm=retract_mm)
    return Instance("", p, size=len(p.waypoints))


@file_loader("transition", (".json",))
def transition_file(path: str) -> Instance:
    """A JSON transition: waypoints, limits and optional TransitionProblem fields."""
    from formulations.transition import TransitionProblem

    try:
        data = json.loads(open(path, encoding="utf-8").read())
        p = TransitionProblem(**data)
    except (OSError, ValueError, TypeError) as exc:
        raise UserError(f"{path}: not a readable transition ({exc})") from None
    return Instance("", p, size=len(p.waypoints))
