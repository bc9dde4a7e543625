"""The built-in slicer (sections, perimeters, fills, cooling); entry point :func:`slice_mesh`."""

from hybridfab.additive.slicing.slicer import apply_min_layer_time, slice_mesh

__all__ = ["slice_mesh", "apply_min_layer_time"]
