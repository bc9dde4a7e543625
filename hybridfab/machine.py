"""Machine profiles (TOML): bed and axes, motion limits, extrusion, head collision geometry,
G-code start/end code, the subtractive head's kinematics, the DNC link and (``[hybrid]``) how
the two heads of a hybrid machine hand over.

Coordinates are millimetres in the bed frame: origin at the bed's front-left corner, X to the
right, Y to the back, Z up from the bed surface. Collision boxes are relative to the nozzle
tip; ``z_min_mm`` is the height of a box's lowest point above the tip.

Two profiles ship in ``hybridfab/profiles/``: ``desktop`` and ``hybrid-gantry`` (the thesis
machine). ``load_machine(name_or_path)`` accepts either a shipped name or a path to a TOML file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hybridfab.config import from_dict, load_toml
from hybridfab.errors import UserError

PROFILE_DIR = Path(__file__).parent / "profiles"


def _require(obj, names, *, positive: bool) -> None:
    """Each named field of ``obj`` must be a finite number > 0 (``positive``) or >= 0; None is
    allowed (an optional value left to its default)."""
    for name in names:
        v = getattr(obj, name)
        if v is None:
            continue
        ok = (v > 0 if positive else v >= 0) and v < math.inf   # NaN fails both
        if not ok:
            raise ValueError(f"{name} must be a {'positive' if positive else 'non-negative'} "
                             f"number, got {v}")


@dataclass(frozen=True)
class Bed:
    x_mm: float
    y_mm: float
    z_mm: float  # maximum print height

    def __post_init__(self):
        _require(self, ("x_mm", "y_mm", "z_mm"), positive=True)


@dataclass(frozen=True)
class Axes:
    """Soft limits of the tool tip in the bed frame (may exceed the bed for parking/purge)."""

    x_min_mm: float = 0.0
    x_max_mm: float | None = None  # default: the bed size
    y_min_mm: float = 0.0
    y_max_mm: float | None = None
    z_min_mm: float = 0.0
    z_max_mm: float | None = None

    def __post_init__(self):
        for ax in "xyz":
            lo, hi = getattr(self, f"{ax}_min_mm"), getattr(self, f"{ax}_max_mm")
            if not math.isfinite(lo) or (hi is not None and not math.isfinite(hi)):
                raise ValueError(f"{ax} limits must be finite numbers, got {lo}, {hi}")
            if hi is not None and hi <= lo:
                raise ValueError(f"{ax}_max_mm ({hi}) must be above {ax}_min_mm ({lo})")


@dataclass(frozen=True)
class AxisValues:
    x: float
    y: float
    z: float
    e: float = 0.0

    def __post_init__(self):
        _require(self, ("x", "y", "z", "e"), positive=False)

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x, self.y, self.z, self.e)


#: the extruder's limits when a profile gives none (PrusaSlicer's machine_max_feedrate_e and
#: machine_max_acceleration_e defaults)
DEFAULT_E_FEED_MM_S = 120.0
DEFAULT_E_ACCEL_MM_S2 = 5000.0


@dataclass(frozen=True)
class Motion:
    """Per-axis limits and planner settings (PrusaSlicer's / Marlin's names in comments)."""

    max_feed_mm_s: AxisValues                   # machine_max_feedrate_{x,y,z,e}
    max_accel_mm_s2: AxisValues                 # machine_max_acceleration_{x,y,z,e}
    accel_print_mm_s2: float = 1500.0           # machine_max_acceleration_extruding
    accel_travel_mm_s2: float = 1500.0          # machine_max_acceleration_travel
    accel_retract_mm_s2: float = 1500.0         # machine_max_acceleration_retracting
    jerk_mm_s: AxisValues = AxisValues(10.0, 10.0, 0.2, 2.5)  # machine_max_jerk_*
    corner_model: Literal["jerk", "junction_deviation", "klipper"] = "jerk"
    junction_deviation_mm: float = 0.013
    square_corner_velocity_mm_s: float = 5.0
    minimum_cruise_ratio: float = 0.5
    travel_speed_mm_s: float = 150.0
    min_travel_rate_mm_s: float = 0.0
    min_extruding_rate_mm_s: float = 0.0

    def __post_init__(self):
        for table, e_default in (("max_feed_mm_s", DEFAULT_E_FEED_MM_S), ("max_accel_mm_s2", DEFAULT_E_ACCEL_MM_S2)):
            vals = getattr(self, table)
            for ax, v in zip("xyz", vals.as_tuple()):
                if not v > 0:
                    raise ValueError(f"{table}.{ax} must be a positive number, got {v}")
            if vals.e == 0:   # not given: the extruder's limit defaults to PrusaSlicer's
                object.__setattr__(self, table, AxisValues(vals.x, vals.y, vals.z, e_default))
        _require(self, ("accel_print_mm_s2", "accel_travel_mm_s2", "accel_retract_mm_s2",
                        "travel_speed_mm_s"), positive=True)
        _require(self, ("junction_deviation_mm", "square_corner_velocity_mm_s", "min_travel_rate_mm_s",
                        "min_extruding_rate_mm_s"), positive=False)
        if not 0 <= self.minimum_cruise_ratio < 1:
            raise ValueError(f"minimum_cruise_ratio must be in [0, 1), got {self.minimum_cruise_ratio}")


@dataclass(frozen=True)
class Extrusion:
    nozzle_diameter_mm: float = 0.4
    filament_diameter_mm: float = 1.75

    def __post_init__(self):
        _require(self, ("nozzle_diameter_mm", "filament_diameter_mm"), positive=True)


@dataclass(frozen=True)
class Cooling:
    min_layer_time_s: float = 5.0      # slowdown_below_layer_time
    min_print_speed_mm_s: float = 10.0  # min_print_speed

    def __post_init__(self):
        _require(self, ("min_layer_time_s", "min_print_speed_mm_s"), positive=False)


@dataclass(frozen=True)
class HeadBox:
    """A part of the print head as an axis-aligned box relative to the nozzle tip.

    x/y extents in mm relative to the tip; ``spans_x`` means the box covers the whole X axis
    (a gantry beam). ``z_min_mm`` is the height of its lowest point above the tip: the box can
    hit a printed part whose top is more than ``z_min_mm`` above the current nozzle height.
    """

    name: str
    z_min_mm: float
    x_min_mm: float = 0.0
    x_max_mm: float = 0.0
    y_min_mm: float = 0.0
    y_max_mm: float = 0.0
    spans_x: bool = False

    def __post_init__(self):
        if not all(math.isfinite(v) for v in (self.z_min_mm, self.x_min_mm, self.x_max_mm,
                                               self.y_min_mm, self.y_max_mm)):
            raise ValueError(f"head box {self.name!r} has a non-finite coordinate")
        if self.y_max_mm < self.y_min_mm or (not self.spans_x and self.x_max_mm < self.x_min_mm):
            raise ValueError(f"head box {self.name!r} has max below min")
        if self.z_min_mm < 0:
            raise ValueError(f"head box {self.name!r} has z_min_mm below the nozzle tip")


@dataclass(frozen=True)
class Head:
    boxes: tuple[HeadBox, ...] = ()


@dataclass(frozen=True)
class GCodeSettings:
    flavor: Literal["marlin", "klipper", "reprap"] = "marlin"
    start: str = ""
    end: str = ""
    relative_e: bool = False


@dataclass(frozen=True)
class HeadBodies:
    """The subtractive head's solid bodies, stacked along the tool axis from the tool tip, in
    the head frame after the B/C rotations (they turn with the head): the tool, a cylinder
    ``tool_diameter_mm`` wide from the tip to ``tool_length_mm`` up the axis; the holder, a
    cylinder ``holder_diameter_mm`` wide and ``holder_length_mm`` long above it; the spindle, a
    box ``spindle_x_mm`` x ``spindle_y_mm`` (along the head frame's x and y) and ``spindle_z_mm``
    long above the holder, centred on the tool axis."""

    tool_diameter_mm: float = 3.175
    tool_length_mm: float = 20.0
    holder_diameter_mm: float = 30.0
    holder_length_mm: float = 40.0
    spindle_x_mm: float = 80.0
    spindle_y_mm: float = 80.0
    spindle_z_mm: float = 120.0

    def __post_init__(self):
        _require(self, ("tool_diameter_mm", "tool_length_mm", "holder_diameter_mm", "holder_length_mm",
                        "spindle_x_mm", "spindle_y_mm", "spindle_z_mm"), positive=True)


@dataclass(frozen=True)
class Subtractive:
    """The 5-axis subtractive head (thesis §4.3): X, Y, Z, then θz about Z, then θy about Y,
    then the tool-tip offset. ``rotary_axes`` names the G-code words for (θy, θz)."""

    tool_offset_mm: tuple[float, float, float] = (0.0, 100.0, 120.0)
    rotary_axes: tuple[str, str] = ("B", "C")
    tilt_max_deg: float = 90.0                 # |θy| limit (reachable normals within this of +Z)
    c_min_deg: float = -36000.0                # θz travel (unwound)
    c_max_deg: float = 36000.0
    c_modulo: bool = False                     # controller wraps θz to [0, 360)
    frame_offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # subtractive vs additive frame
    feed_carve_mm_min: float = 600.0
    feed_plunge_mm_min: float = 200.0
    feed_travel_mm_min: float = 3000.0
    safe_height_mm: float = 5.0                # lift above the surface for transitions
    spindle_rpm: float = 12000.0
    # travel of the X, Y, Z axes (the carriage reference point, not the tip); None: the tip's
    # soft limits ([axes]) shifted by -tool_offset_mm, i.e. the travel at theta_y = theta_z = 0
    joint_min_mm: tuple[float, float, float] | None = None
    joint_max_mm: tuple[float, float, float] | None = None
    bodies: HeadBodies = HeadBodies()          # [subtractive.bodies]: tool, holder, spindle
    # the rotary axes' limits, (theta_y, theta_z) i.e. the words of rotary_axes: the estimator
    # times every move so that each rotary axis stays within them, as a controller does
    rotary_feed_deg_s: tuple[float, float] = (90.0, 180.0)
    rotary_accel_deg_s2: tuple[float, float] = (360.0, 720.0)

    def __post_init__(self):
        _require(self, ("feed_carve_mm_min", "feed_plunge_mm_min", "feed_travel_mm_min"), positive=True)
        for key in ("rotary_feed_deg_s", "rotary_accel_deg_s2"):
            vals = getattr(self, key)
            if len(vals) != 2 or not all(math.isfinite(v) and v > 0 for v in vals):
                raise ValueError(f"{key} must be two positive numbers (theta_y, theta_z), got {list(vals)}")
        _require(self, ("safe_height_mm", "spindle_rpm"), positive=False)
        if not 0 < self.tilt_max_deg <= 180:
            raise ValueError(f"tilt_max_deg must be in (0, 180], got {self.tilt_max_deg}")
        if not self.c_min_deg < self.c_max_deg:
            raise ValueError(f"c_min_deg ({self.c_min_deg}) must be below c_max_deg ({self.c_max_deg})")
        vecs = [self.tool_offset_mm, self.frame_offset_mm, self.joint_min_mm or (), self.joint_max_mm or ()]
        if not all(math.isfinite(v) for vec in vecs for v in vec):
            raise ValueError("tool_offset_mm, frame_offset_mm and the joint limits must be finite")


@dataclass(frozen=True)
class DNC:
    protocol: Literal["marlin", "grbl", "buffered"] = "marlin"
    baud: int = 115200
    rx_buffer_bytes: int = 128
    command_queue: int = 4
    checksum_every_line: bool = False
    queue_query: str = "M400"                  # buffered protocol: command that asks the queue length
    queue_reply: str = r"queue:(\d+)"          # regex with one group: instructions queued
    queue_low: int = 8
    queue_size: int = 16
    advanced_ok: bool | None = None            # Marlin ADVANCED_OK; unset: detected from the first ok
    quiet_s: float = 2.5                       # no ok/busy this long with lines in flight: prod (lost ok)
    history_lines: int = 1000                  # sent lines kept for resend requests
    numbered_prods: bool = True                # lost-ok prods numbered + checksummed (false: plain M105)
    grbl_axes: str = "XYZ"                     # axis words a GRBL controller takes (grblHAL with 5 axes: "XYZBC")

    def __post_init__(self):
        _require(self, ("baud", "rx_buffer_bytes", "command_queue", "queue_size"), positive=True)
        _require(self, ("queue_low",), positive=False)


@dataclass(frozen=True)
class Hybrid:
    """``[hybrid]``: how the two heads of a hybrid machine hand over (the plan's run list and,
    with one controller, its single program ``hybrid.gcode``).

    controller : "one" -- one controller runs both heads: the plan writes ``hybrid.gcode`` and
        each head's first program starts with the switch G-code; "separate" -- each head has
        its own controller and a person does the switch (``manual_to_*``, in the run list)
    to_subtractive, to_additive : the switch G-code; ``{park_x}``, ``{park_y}``, ``{park_z}``
        (``park_additive_mm``) and ``{spindle_rpm}`` are filled in
    """

    controller: Literal["one", "separate"] = "one"
    switch_s: float = 30.0                     # time of one head switch, s
    park_additive_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)   # the additive head waits here
    to_subtractive: str = ""
    to_additive: str = ""
    manual_to_subtractive: str = "switch to the subtractive head: park the additive head and start the spindle"
    manual_to_additive: str = "switch to the additive head: stop the spindle and park the subtractive head"
    # DNC protocol of the spindle's programs; None: the profile's [dnc] protocol (one controller).
    # A GRBL controller takes only the axis words of [dnc] grbl_axes (GRBL 1.1: XYZ, no B/C).
    subtractive_protocol: Literal["marlin", "grbl", "buffered"] | None = None

    def __post_init__(self):
        _require(self, ("switch_s",), positive=False)
        if not all(math.isfinite(v) for v in self.park_additive_mm):
            raise ValueError(f"park_additive_mm must be three finite numbers, got {list(self.park_additive_mm)}")
        for name in ("to_subtractive", "to_additive"):
            try:
                self.switch_code(name, 0.0)
            except (KeyError, IndexError, ValueError) as exc:
                raise ValueError(f"{name}: bad placeholder {exc}; use {{park_x}}, {{park_y}}, {{park_z}}, "
                                 f"{{spindle_rpm}} (a literal brace as {{{{ or }}}})") from None

    def switch_code(self, name: str, spindle_rpm: float) -> str:
        """``to_subtractive`` or ``to_additive`` with its placeholders filled in (no blank edges)."""
        x, y, z = self.park_additive_mm
        text = getattr(self, name).format(park_x=f"{x:g}", park_y=f"{y:g}", park_z=f"{z:g}",
                                          spindle_rpm=f"{spindle_rpm:g}")
        return text.strip("\n")


@dataclass(frozen=True)
class Machine:
    name: str
    bed: Bed
    motion: Motion
    description: str = ""
    axes: Axes = Axes()
    extrusion: Extrusion = Extrusion()
    cooling: Cooling = Cooling()
    head: Head = Head()
    gcode: GCodeSettings = GCodeSettings()
    subtractive: Subtractive | None = None
    dnc: DNC = DNC()
    hybrid: Hybrid | None = None               # [hybrid]: head switches (profiles with both heads)
    source: str = field(default="", compare=False)

    @property
    def limits(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """((xmin, xmax), (ymin, ymax), (zmin, zmax)) soft limits of the tool tip, mm."""
        a = self.axes
        return ((a.x_min_mm, self.bed.x_mm if a.x_max_mm is None else a.x_max_mm),
                (a.y_min_mm, self.bed.y_mm if a.y_max_mm is None else a.y_max_mm),
                (a.z_min_mm, self.bed.z_mm if a.z_max_mm is None else a.z_max_mm))

    @property
    def gantry_clearance_mm(self) -> float:
        """Height above the tip of the lowest box that spans the whole X axis (inf if none)."""
        zs = [b.z_min_mm for b in self.head.boxes if b.spans_x]
        return min(zs) if zs else float("inf")


def shipped_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def load_machine(name_or_path: str | Path) -> Machine:
    """A shipped profile by name (``desktop``, ``hybrid-gantry``) or a profile TOML by path."""
    p = Path(name_or_path)
    if p.suffix != ".toml" and not p.exists():
        cand = PROFILE_DIR / f"{name_or_path}.toml"
        if not cand.is_file():
            raise UserError(f"unknown machine {str(name_or_path)!r}; shipped profiles: "
                            f"{', '.join(shipped_profiles())}, or give a path to a profile TOML")
        p = cand
    data = load_toml(p, "machine profile")
    data.setdefault("name", p.stem)
    m = from_dict(Machine, data, f"machine profile {p.name}")
    object.__setattr__(m, "source", str(p))
    return m
