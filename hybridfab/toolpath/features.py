"""Extrusion feature types, and how PrusaSlicer's and Cura's ``;TYPE:`` labels map onto them.

A feature names *what* a path prints (external perimeter, sparse infill...). Labels read from
foreign G-code are kept verbatim next to the feature so that they can be written back unchanged.
"""

from __future__ import annotations

import enum


class Feature(enum.StrEnum):
    EXTERNAL_PERIMETER = "external_perimeter"
    PERIMETER = "perimeter"
    OVERHANG_PERIMETER = "overhang_perimeter"
    SOLID_INFILL = "solid_infill"
    TOP = "top"                       # top solid infill
    BOTTOM = "bottom"                 # bottom solid infill
    SPARSE_INFILL = "sparse_infill"
    BRIDGE_INFILL = "bridge_infill"
    GAP_FILL = "gap_fill"
    SKIRT = "skirt"
    BRIM = "brim"
    SUPPORT = "support"
    SUPPORT_INTERFACE = "support_interface"
    WIPE_TOWER = "wipe_tower"
    IRONING = "ironing"
    CUSTOM = "custom"
    TRAVEL = "travel"                 # not an extrusion: travel, retract, lift, wipe
    OTHER = "other"                   # an extrusion whose label we do not know

    @property
    def is_extrusion(self) -> bool:
        return self is not Feature.TRAVEL

    @property
    def prusa_label(self) -> str:
        return _TO_PRUSA[self]


#: PrusaSlicer / SuperSlicer / OrcaSlicer ``;TYPE:`` names (lower-cased) → feature
PRUSA_LABELS = {
    "external perimeter": Feature.EXTERNAL_PERIMETER,
    "outer wall": Feature.EXTERNAL_PERIMETER,
    "perimeter": Feature.PERIMETER,
    "inner wall": Feature.PERIMETER,
    "overhang perimeter": Feature.OVERHANG_PERIMETER,
    "overhang wall": Feature.OVERHANG_PERIMETER,
    "solid infill": Feature.SOLID_INFILL,
    "internal solid infill": Feature.SOLID_INFILL,
    "top solid infill": Feature.TOP,
    "top surface": Feature.TOP,
    "bottom solid infill": Feature.BOTTOM,
    "bottom surface": Feature.BOTTOM,
    "internal infill": Feature.SPARSE_INFILL,
    "sparse infill": Feature.SPARSE_INFILL,
    "bridge infill": Feature.BRIDGE_INFILL,
    "internal bridge infill": Feature.BRIDGE_INFILL,
    "gap fill": Feature.GAP_FILL,
    "skirt/brim": Feature.SKIRT,
    "skirt": Feature.SKIRT,
    "brim": Feature.BRIM,
    "support material": Feature.SUPPORT,
    "support": Feature.SUPPORT,
    "support material interface": Feature.SUPPORT_INTERFACE,
    "support interface": Feature.SUPPORT_INTERFACE,
    "wipe tower": Feature.WIPE_TOWER,
    "prime tower": Feature.WIPE_TOWER,
    "ironing": Feature.IRONING,
    "custom": Feature.CUSTOM,
}

#: Cura ``;TYPE:`` names → feature
CURA_LABELS = {
    "wall-outer": Feature.EXTERNAL_PERIMETER,
    "wall-inner": Feature.PERIMETER,
    "skin": Feature.SOLID_INFILL,
    "top-surface": Feature.TOP,
    "fill": Feature.SPARSE_INFILL,
    "skirt": Feature.SKIRT,
    "support": Feature.SUPPORT,
    "support-interface": Feature.SUPPORT_INTERFACE,
    "support-infill": Feature.SUPPORT,
    "prime-tower": Feature.WIPE_TOWER,
}

_TO_PRUSA = {
    Feature.EXTERNAL_PERIMETER: "External perimeter",
    Feature.PERIMETER: "Perimeter",
    Feature.OVERHANG_PERIMETER: "Overhang perimeter",
    Feature.SOLID_INFILL: "Solid infill",
    Feature.TOP: "Top solid infill",
    # PrusaSlicer has no bottom role: it writes bottom layers as "Solid infill" (its G-code viewer
    # knows only its own role names); reading, "Bottom solid infill" is still understood
    Feature.BOTTOM: "Solid infill",
    Feature.SPARSE_INFILL: "Internal infill",
    Feature.BRIDGE_INFILL: "Bridge infill",
    Feature.GAP_FILL: "Gap fill",
    Feature.SKIRT: "Skirt/Brim",
    Feature.BRIM: "Skirt/Brim",
    Feature.SUPPORT: "Support material",
    Feature.SUPPORT_INTERFACE: "Support material interface",
    Feature.WIPE_TOWER: "Wipe tower",
    Feature.IRONING: "Ironing",
    Feature.CUSTOM: "Custom",
    Feature.TRAVEL: "Travel",
    Feature.OTHER: "Other",
}


def feature_from_label(label: str | None) -> Feature:
    """The feature for a raw ``;TYPE:`` label (PrusaSlicer, Cura or our own); OTHER if unknown."""
    if not label:
        return Feature.OTHER
    key = label.strip().lower()
    if key in PRUSA_LABELS:
        return PRUSA_LABELS[key]
    if key in CURA_LABELS:
        return CURA_LABELS[key]
    try:
        return Feature(key)
    except ValueError:
        return Feature.OTHER
