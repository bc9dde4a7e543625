"""The job file's ``[plan]`` table: how the print plan sequences, moves between blocks and writes.

Every key is optional (a job's ``[solvers]`` table, :mod:`hybridfab.driver`, overrides the
solver keys here)::

    [plan]
    strategy = "auto"            # default: the [layout] strategy; "auto" | "layer" | "band" | "sequential"
    flavor = "marlin"            # default: the machine's; "marlin" | "klipper" | "reprap"
    label_objects = true         # M486 / EXCLUDE_OBJECT labels around every part's moves
    band_divisors = [1, 2, 3]    # bands of the full head clearance, 1/2, 1/3 of it... (cheapest wins)
    z_hop_mm = 1.0               # clearance above everything printed along an inter-part move
    xy_margin_mm = 1.0           # head boxes grown by this for the clearance test
    cooling = true               # minimum layer time counted (and written) per part and layer
    transition_solver = "stop"   # "stop" (sharp corners) | "toppra" | "socp": times and rounds every move
    deviation_mm = 0.5           # toppra: how far a rounded corner may leave the polyline
    tsp_solver = "circuit"       # tsp stage solver re-ordering the chosen plan's bands ("" = fast path only)
    time_limit_s = 2.0           # per tsp / transition solve
    estimate = true              # re-time the written G-code with the estimator (cross-check)
    verify = true                # run the independent verifier on the written G-code
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from hybridfab.driver import DEFAULT_CHAINS


@dataclass(frozen=True)
class PlanSettings:
    strategy: Literal["auto", "layer", "band", "sequential"] | None = None
    flavor: Literal["marlin", "klipper", "reprap"] | None = None
    label_objects: bool = True
    band_divisors: tuple[int, ...] = (1, 2, 3)
    z_hop_mm: float = 1.0
    xy_margin_mm: float = 1.0
    cooling: bool = True
    transition_solver: str = DEFAULT_CHAINS["transition"][0]
    deviation_mm: float = 0.5
    tsp_solver: str | None = DEFAULT_CHAINS["tsp"][0]   # None or "": the fast evaluator only
    time_limit_s: float = 2.0
    estimate: bool = True
    verify: bool = True

    def __post_init__(self):
        if not self.band_divisors or any(int(d) != d or d < 1 for d in self.band_divisors):
            raise ValueError(f"band_divisors must be a list of integers >= 1, got {list(self.band_divisors)}")
        for name in ("z_hop_mm", "xy_margin_mm", "deviation_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ValueError(f"time_limit_s must be a positive number of seconds, got {self.time_limit_s}")
