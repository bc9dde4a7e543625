"""The toolpath model: Plate → PartToolpath → Layer (z, height) → Island → Path.

A :class:`Path` is a polyline of consecutive G1 segments with one feature (external perimeter,
sparse infill..., or ``Feature.TRAVEL`` for travels, retractions and wipes); per segment it
keeps the filament fed (``e_mm``, negative for a retraction), the feed rate and the extrusion
width, so that the G-code can be written back exactly, timed, and the printed material located.
Travels inside a layer (between perimeters and infill) are paths of the part; the move from
one island or part to the next is the writer's (or the print planner's) job, except in an
imported file, where the original approach travel is kept as the first path of the island.

All coordinates are millimetres in the bed frame; filament amounts are millimetres of filament.
Shared domain data: the slicer, the G-code importer and the print planner (``additive/``) build it,
the G-code writers (``gcode/``) read it; it imports neither.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from hybridfab.toolpath.features import Feature


def bead_area_mm2(width_mm, height_mm):
    """Cross-section of an extruded bead: a rectangle with round ends, (w − h)·h + π(h/2)²."""
    w = np.asarray(width_mm, dtype=float)
    h = np.asarray(height_mm, dtype=float)
    return (w - h) * h + math.pi * (h / 2) ** 2


def filament_area_mm2(diameter_mm: float) -> float:
    return math.pi * (diameter_mm / 2) ** 2


@dataclass
class Path:
    """Consecutive moves of one feature.

    xyz : (n + 1, 3) float, mm -- vertices; segment k goes from xyz[k] to xyz[k + 1]
    e_mm : (n,) float, mm of filament per segment (a zero-length segment with e < 0 is a retraction)
    feed_mm_s : (n,) float, mm/s
    width_mm : (n,) float, mm (0 for travels)
    height_mm : float, mm -- layer height the bead was sliced for
    label : the ``;TYPE:`` text to write (defaults to PrusaSlicer's name of the feature)
    before : raw G-code lines to emit before the path (fan, acceleration... from an imported file)
    """

    xyz: np.ndarray
    e_mm: np.ndarray
    feed_mm_s: np.ndarray
    feature: Feature
    width_mm: np.ndarray
    height_mm: float
    label: str = ""
    before: tuple[str, ...] = ()

    def __post_init__(self):
        self.xyz = np.asarray(self.xyz, dtype=float).reshape(-1, 3)
        n = max(len(self.xyz) - 1, 0)
        self.e_mm = np.broadcast_to(np.asarray(self.e_mm, dtype=float), (n,)).copy()
        self.feed_mm_s = np.broadcast_to(np.asarray(self.feed_mm_s, dtype=float), (n,)).copy()
        self.width_mm = np.broadcast_to(np.asarray(self.width_mm, dtype=float), (n,)).copy()
        if not self.label:
            self.label = self.feature.prusa_label

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def extrusion(cls, xy, z_mm: float, *, feature: Feature, width_mm: float, height_mm: float,
                  speed_mm_s: float, filament_diameter_mm: float = 1.75, flow: float = 1.0) -> Path:
        """An extrusion along ``xy`` ((k, 2) mm) at height ``z_mm``; E from the bead cross-section."""
        xy = np.asarray(xy, dtype=float)
        xyz = np.c_[xy, np.full(len(xy), z_mm)]
        seg = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        e = seg * float(bead_area_mm2(width_mm, height_mm)) * flow / filament_area_mm2(filament_diameter_mm)
        return cls(xyz, e, speed_mm_s, feature, width_mm, height_mm)

    @classmethod
    def travel(cls, points, *, speed_mm_s: float, retract_mm: float = 0.0,
               retract_speed_mm_s: float = 35.0, z_hop_mm: float = 0.0,
               z_speed_mm_s: float | None = None) -> Path:
        """A travel through ``points`` ((k, 3) mm), with optional retraction and Z-hop.

        The retraction (an E-only segment) comes first, then the lift, the moves, the descent
        and the unretraction, as firmware-agnostic slicers write them.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        vz = z_speed_mm_s or speed_mm_s
        xyz, e, f = [pts[0]], [], []
        if retract_mm > 0:
            xyz.append(pts[0])
            e.append(-retract_mm)
            f.append(retract_speed_mm_s)
        if z_hop_mm > 0:
            xyz.append(pts[0] + (0, 0, z_hop_mm))
            e.append(0.0)
            f.append(vz)
            for p in pts[1:]:
                xyz.append(p + (0, 0, z_hop_mm))
                e.append(0.0)
                f.append(speed_mm_s)
            xyz.append(pts[-1])
            e.append(0.0)
            f.append(vz)
        else:
            for p in pts[1:]:
                xyz.append(p)
                e.append(0.0)
                f.append(speed_mm_s)
        if retract_mm > 0:
            xyz.append(pts[-1])
            e.append(retract_mm)
            f.append(retract_speed_mm_s)
        return cls(np.array(xyz), np.array(e), np.array(f), Feature.TRAVEL, 0.0, 0.0)

    # -- properties -----------------------------------------------------------------------------
    @property
    def n_segments(self) -> int:
        return len(self.e_mm)

    @property
    def is_travel(self) -> bool:
        return self.feature is Feature.TRAVEL

    @property
    def start(self) -> np.ndarray:
        return self.xyz[0]

    @property
    def end(self) -> np.ndarray:
        return self.xyz[-1]

    @property
    def segment_lengths_mm(self) -> np.ndarray:
        return np.linalg.norm(np.diff(self.xyz, axis=0), axis=1)

    @property
    def length_mm(self) -> float:
        return float(self.segment_lengths_mm.sum())

    @property
    def extruded_mm(self) -> float:
        """Filament pushed by extruding segments (segments that move and feed)."""
        if self.is_travel:
            return 0.0
        moving = self.segment_lengths_mm > 0
        return float(self.e_mm[moving & (self.e_mm > 0)].sum())

    @property
    def nominal_time_s(self) -> float:
        """Length over feed rate, segment by segment (no acceleration): a lower bound."""
        L = self.segment_lengths_mm
        t = np.where(L > 0, L, np.abs(self.e_mm)) / np.maximum(self.feed_mm_s, 1e-9)
        return float(t.sum())

    def reversed(self) -> Path:
        return replace(self, xyz=self.xyz[::-1].copy(), e_mm=self.e_mm[::-1].copy(),
                       feed_mm_s=self.feed_mm_s[::-1].copy(), width_mm=self.width_mm[::-1].copy())

    def translated(self, dx: float, dy: float, dz: float = 0.0) -> Path:
        # the fields were checked when this path was made: a copy without __post_init__ (the
        # plate of a 100-part plan translates ~300k paths)
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.xyz = self.xyz + (dx, dy, dz)
        out.e_mm, out.feed_mm_s, out.width_mm = self.e_mm.copy(), self.feed_mm_s.copy(), self.width_mm.copy()
        return out

    def with_speed_factor(self, factor: float, min_speed_mm_s: float = 0.0) -> Path:
        """Extrusion feed rates scaled by ``factor`` but not below ``min_speed_mm_s``."""
        f = np.maximum(self.feed_mm_s * factor, np.minimum(self.feed_mm_s, min_speed_mm_s))
        return replace(self, feed_mm_s=f, e_mm=self.e_mm.copy(), xyz=self.xyz.copy(),
                       width_mm=self.width_mm.copy())


@dataclass
class Island:
    """A connected region of one layer of one part, printed in one go.

    outline : the region as a shapely (Multi)Polygon when known (our slicer), else None
    """

    paths: list[Path] = field(default_factory=list)
    outline: object = None

    @property
    def extrusions(self) -> list[Path]:
        return [p for p in self.paths if not p.is_travel]

    @property
    def start(self) -> np.ndarray:
        return self.paths[0].start

    @property
    def end(self) -> np.ndarray:
        return self.paths[-1].end

    @property
    def extruded_mm(self) -> float:
        return sum(p.extruded_mm for p in self.paths)

    def without_approach(self) -> Island:
        """The island without its leading travel paths (to re-plan the move into it)."""
        k = 0
        while k < len(self.paths) and self.paths[k].is_travel:
            k += 1
        return Island(self.paths[k:], self.outline)

    def translated(self, dx: float, dy: float, dz: float = 0.0) -> Island:
        out = None
        if self.outline is not None:
            from shapely import affinity

            out = affinity.translate(self.outline, dx, dy)
        return Island([p.translated(dx, dy, dz) for p in self.paths], out)


@dataclass
class Layer:
    """One layer of one part: top at ``z_mm``, ``height_mm`` thick."""

    z_mm: float
    height_mm: float
    islands: list[Island] = field(default_factory=list)
    index: int = 0

    def paths(self) -> Iterator[Path]:
        for isl in self.islands:
            yield from isl.paths

    @property
    def extruded_mm(self) -> float:
        return sum(i.extruded_mm for i in self.islands)

    def xy_points(self, *, skirt: bool = False) -> np.ndarray:
        """(k, 2) float, mm: vertices of every extrusion of the layer (the skirt only if asked:
        it is one layer high and surrounds other parts too)."""
        pts = [p.xyz[:, :2] for p in self.paths()
               if not p.is_travel and (skirt or p.feature is not Feature.SKIRT)]
        return np.vstack(pts) if pts else np.zeros((0, 2))

    def nominal_time_s(self) -> float:
        return sum(p.nominal_time_s for p in self.paths())


@dataclass
class PartToolpath:
    """All layers of one part, bottom to top."""

    name: str
    layers: list[Layer] = field(default_factory=list)
    source: str = ""                 # mesh file, or "gcode:<file>" for an import
    warnings: list[str] = field(default_factory=list)
    #: set by :meth:`translated`: (the part this one was first translated from, the (dx, dy, dz)
    #: offsets applied one after the other). Whatever depends only on relative positions (layer
    #: times) is computed once on that part; toolpaths are not changed in place once translated
    origin: tuple | None = field(default=None, compare=False, repr=False)

    @property
    def height_mm(self) -> float:
        """Top of the highest layer that extrudes (0 for an empty part)."""
        zs = [lay.z_mm for lay in self.layers if lay.extruded_mm > 0]
        return max(zs) if zs else 0.0

    def printed_height_mm(self, n_layers: int) -> float:
        """Height of the part once its first ``n_layers`` layers are printed."""
        zs = [lay.z_mm for lay in self.layers[:n_layers] if lay.extruded_mm > 0]
        return max(zs) if zs else 0.0

    def footprint(self, n_layers: int | None = None):
        """Convex hull (shapely Polygon) of everything extruded in the first ``n_layers`` layers
        (skirt excluded)."""
        import shapely

        pts = [lay.xy_points() for lay in self.layers[:n_layers]]
        pts = [p for p in pts if len(p)]
        if not pts:
            return shapely.Polygon()
        pts = np.vstack(pts)
        if len(pts) < 2:
            return shapely.MultiPoint(pts).convex_hull
        # the hull of the vertices as one line string: GEOS reads the same coordinates in the
        # same order as from a MultiPoint (same hull), without making a Point per vertex (a
        # 100-part plate has ~10^7 of them: 8 s as points, 0.5 s as a line)
        return shapely.convex_hull(shapely.linestrings(pts))

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the extrusion, mm."""
        pts = [lay.xy_points() for lay in self.layers]
        pts = np.vstack([p for p in pts if len(p)] or [np.zeros((1, 2))])
        return (*pts.min(axis=0), *pts.max(axis=0))

    @property
    def extruded_mm(self) -> float:
        return sum(lay.extruded_mm for lay in self.layers)

    def extruded_by_feature(self) -> dict[Feature, float]:
        out: dict[Feature, float] = {}
        for lay in self.layers:
            for p in lay.paths():
                if not p.is_travel:
                    out[p.feature] = out.get(p.feature, 0.0) + p.extruded_mm
        return out

    def extruded_by_label(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for lay in self.layers:
            for p in lay.paths():
                if not p.is_travel:
                    out[p.label] = out.get(p.label, 0.0) + p.extruded_mm
        return out

    def translated(self, dx: float, dy: float, dz: float = 0.0) -> PartToolpath:
        root, shifts = self.origin if self.origin is not None else (self, ())
        return PartToolpath(self.name, [Layer(lay.z_mm + dz, lay.height_mm,
                                              [i.translated(dx, dy, dz) for i in lay.islands], lay.index)
                                        for lay in self.layers], self.source, list(self.warnings),
                            origin=(root, (*shifts, (dx, dy, dz))))


@dataclass
class Plate:
    """The parts on the bed, and (for an imported file) its own start/end code and block order.

    sequence : (part index, layer index) blocks in print order; None means layer by layer
    start_lines / end_lines : raw G-code before the first and after the last block (imported
        files); empty means the writer uses the machine profile's start and end code
    """

    parts: list[PartToolpath] = field(default_factory=list)
    sequence: list[tuple[int, int]] | None = None
    start_lines: list[str] = field(default_factory=list)
    end_lines: list[str] = field(default_factory=list)
    relative_e: bool | None = None
    start_position: tuple[float, float, float] | None = None   # imported: where start_lines end
    end_e_register: float | None = None                         # imported: E before end_lines
    explicit_travels: bool = False   # imported: travels and retractions are all in the paths
    source: str = ""
    warnings: list[str] = field(default_factory=list)

    def layer_by_layer(self) -> list[tuple[int, int]]:
        """Blocks ordered by layer height, parts in plate order within a height."""
        blocks = [(round(lay.z_mm, 4), k, j) for k, part in enumerate(self.parts)
                  for j, lay in enumerate(part.layers)]
        return [(k, j) for _, k, j in sorted(blocks)]

    def one_by_one(self) -> list[tuple[int, int]]:
        return [(k, j) for k, part in enumerate(self.parts) for j in range(len(part.layers))]

    @property
    def extruded_mm(self) -> float:
        return sum(p.extruded_mm for p in self.parts)


def block_paths(layer: Layer):
    """A layer's paths as the planner writes them: without leading and trailing travels (the
    planner's own move replaces them), plus the raw lines those travels carried (lead, tail)."""
    paths = list(layer.paths())
    a, b = 0, len(paths)
    while a < b and paths[a].is_travel:
        a += 1
    while b > a and paths[b - 1].is_travel:
        b -= 1
    lead = [line for p in paths[:a] for line in p.before]
    tail = [line for p in paths[b:] for line in p.before]
    return paths[a:b], lead, tail
