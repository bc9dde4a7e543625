"""Slicing settings: the job file's ``[slicing]`` table.

Defaults follow the thesis experiments (0.2 mm layers, 0.4 mm extrusion width, 16.7 % infill)
and PrusaSlicer's default speeds. Load a table with ``SliceSettings.from_dict(table)`` (strict:
unknown keys are rejected with a suggestion) and override single values from the command line
with :func:`apply_overrides` (``["perimeters=3", "infill_density=0.2"]``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from hybridfab.config import from_dict, suggest
from hybridfab.errors import UserError


@dataclass(frozen=True)
class TravelSettings:
    """How the emitter fills the gap between two paths that do not touch
    (:meth:`SliceSettings.travel_settings` derives them from the ``[slicing]`` table)."""

    speed_mm_s: float = 150.0
    retract_mm: float = 0.8
    retract_speed_mm_s: float = 35.0
    retract_min_travel_mm: float = 1.0
    z_hop_mm: float = 0.0
    z_speed_mm_s: float = 12.0


@dataclass(frozen=True)
class SliceSettings:
    layer_height_mm: float = 0.2
    first_layer_height_mm: float = 0.2
    extrusion_width_mm: float = 0.4
    perimeters: int = 2
    top_layers: int = 3
    bottom_layers: int = 3
    infill_density: float = 0.167            # fraction 0-1
    infill_pattern: Literal["rectilinear", "grid"] = "rectilinear"
    infill_angle_deg: float = 45.0           # alternates +/- from layer to layer
    seam: Literal["aligned", "nearest"] = "aligned"
    perimeter_order: Literal["inside_out", "outside_in"] = "inside_out"
    skirt_loops: int = 0
    skirt_distance_mm: float = 3.0
    brim_width_mm: float = 0.0
    min_layer_time_s: float | None = None    # None: the machine profile's cooling setting
    min_print_speed_mm_s: float | None = None
    retract_length_mm: float = 0.8
    retract_speed_mm_s: float = 35.0
    retract_min_travel_mm: float = 2.0
    z_hop_mm: float = 0.0
    travel_speed_mm_s: float = 150.0
    z_travel_speed_mm_s: float = 12.0
    external_perimeter_speed_mm_s: float = 30.0
    perimeter_speed_mm_s: float = 60.0
    solid_infill_speed_mm_s: float = 20.0
    top_speed_mm_s: float = 15.0
    bottom_speed_mm_s: float = 20.0
    sparse_infill_speed_mm_s: float = 80.0
    skirt_speed_mm_s: float = 30.0
    first_layer_speed_mm_s: float = 30.0
    extrusion_multiplier: float = 1.0
    min_feature_area_mm2: float = 0.01       # islands and fills below this are dropped
    solid_infill_below_area_mm2: float = 70.0  # sparse infill regions smaller than this are solid
    external_infill_margin_mm: float = 3.0   # top / bottom solid areas grow this far into the infill
    gap_fill_speed_mm_s: float = 20.0
    # support material: "auto" (on the bed or on the part), "buildplate" (on the bed only), "none"
    support: Literal["none", "auto", "buildplate"] = "auto"
    support_threshold_deg: float = 45.0      # overhang angle from the vertical beyond which to support
    support_z_gap_mm: float = 0.2            # between the support's top and the supported surface
    support_xy_gap_mm: float = 0.6           # between the support and the part's walls
    support_spacing_mm: float = 2.0          # line spacing of the sparse support body
    support_interface_layers: int = 2        # dense layers under the supported surface
    support_speed_mm_s: float = 60.0
    support_base_expansion_mm: float = 3.0   # the first support layer grows this far on the bed
    # bridges: a surface over the void anchored on two sides, printed straight across
    bridge_max_span_mm: float = 10.0         # longer spans get support under them
    bridge_speed_mm_s: float = 25.0
    bridge_flow_ratio: float = 1.0           # times a round thread of the extrusion width
    engine: Literal["builtin", "prusaslicer"] = "builtin"   # who slices in `plan`
    prusaslicer_config: str | None = None    # engine "prusaslicer": the user's exported profile (.ini)

    def __post_init__(self):
        checks = [
            (self.layer_height_mm > 0, "layer_height_mm must be > 0"),
            (self.first_layer_height_mm > 0, "first_layer_height_mm must be > 0"),
            (self.extrusion_width_mm > self.layer_height_mm,
             "extrusion_width_mm must be larger than layer_height_mm"),
            (self.perimeters >= 0, "perimeters must be >= 0"),
            (self.top_layers >= 0 and self.bottom_layers >= 0, "top_layers/bottom_layers must be >= 0"),
            (0.0 <= self.infill_density <= 1.0, "infill_density is a fraction between 0 and 1"),
            (self.skirt_loops >= 0 and self.brim_width_mm >= 0, "skirt_loops/brim_width_mm must be >= 0"),
            (self.retract_length_mm >= 0 and self.z_hop_mm >= 0, "retract_length_mm/z_hop_mm must be >= 0"),
            (self.extrusion_multiplier > 0, "extrusion_multiplier must be > 0"),
            (0.0 < self.support_threshold_deg < 90.0,
             "support_threshold_deg is an angle from the vertical, between 0 and 90"),
            (self.support_z_gap_mm >= 0 and self.support_xy_gap_mm >= 0,
             "support_z_gap_mm/support_xy_gap_mm must be >= 0"),
            (self.support_spacing_mm >= self.extrusion_width_mm,
             "support_spacing_mm must be at least the extrusion width"),
            (self.support_interface_layers >= 0, "support_interface_layers must be >= 0"),
            (self.support_base_expansion_mm >= 0, "support_base_expansion_mm must be >= 0"),
            (self.bridge_max_span_mm >= 0, "bridge_max_span_mm must be >= 0"),
            (self.bridge_flow_ratio > 0, "bridge_flow_ratio must be > 0"),
            (self.solid_infill_below_area_mm2 >= 0 and self.external_infill_margin_mm >= 0,
             "solid_infill_below_area_mm2/external_infill_margin_mm must be >= 0"),
            (self.prusaslicer_config is None or self.engine == "prusaslicer",
             'prusaslicer_config is only read by engine = "prusaslicer"; set it or remove prusaslicer_config'),
        ]
        for name in ("travel_speed_mm_s", "external_perimeter_speed_mm_s", "perimeter_speed_mm_s",
                     "solid_infill_speed_mm_s", "top_speed_mm_s", "bottom_speed_mm_s",
                     "sparse_infill_speed_mm_s", "skirt_speed_mm_s", "first_layer_speed_mm_s",
                     "retract_speed_mm_s", "z_travel_speed_mm_s", "gap_fill_speed_mm_s",
                     "support_speed_mm_s", "bridge_speed_mm_s"):
            checks.append((getattr(self, name) > 0, f"{name} must be > 0"))
        for ok, msg in checks:
            if not ok:
                raise UserError(f"slicing settings: {msg}")

    @classmethod
    def from_dict(cls, data: dict, where: str = "[slicing]") -> SliceSettings:
        return from_dict(cls, dict(data), where)

    def travel_settings(self):
        """The writer's travel settings (retraction, Z-hop, speeds) from these settings."""
        return TravelSettings(speed_mm_s=self.travel_speed_mm_s, retract_mm=self.retract_length_mm,
                              retract_speed_mm_s=self.retract_speed_mm_s,
                              retract_min_travel_mm=self.retract_min_travel_mm, z_hop_mm=self.z_hop_mm,
                              z_speed_mm_s=self.z_travel_speed_mm_s)

    @property
    def spacing_mm(self) -> float:
        """Centre distance of touching beads: w − h(1 − π/4) (the bead's equivalent rectangle)."""
        return self.extrusion_width_mm - self.layer_height_mm * (1 - 3.141592653589793 / 4)


def apply_overrides(settings: SliceSettings, pairs: list[str]) -> SliceSettings:
    """Override settings from ``key=value`` strings (values parsed as TOML scalars)."""
    import tomllib

    fields = {f.name: f for f in dataclasses.fields(SliceSettings)}
    data = {f: getattr(settings, f) for f in fields}
    for pair in pairs:
        if "=" not in pair:
            raise UserError(f"--set expects key=value, got {pair!r}")
        key, text = (s.strip() for s in pair.split("=", 1))
        if key not in fields:
            raise UserError(f"unknown setting {key!r}{suggest(key, fields)}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text           # a bare word: a string (e.g. infill_pattern=grid)
        data[key] = value
    return from_dict(SliceSettings, data, "slicing settings")
