"""The move model: every motion of a G-code program as a row of a columnar table.

``MoveTable`` holds one row per elementary move (an arc G2/G3 becomes several rows, one per
linear piece, sharing its line number and an ``arc`` index) and one row per timed non-move
command (dwell, heating, homing...). Positions are absolute, in millimetres, in the machine
frame whatever G20/G91/M83/G92 the file used. Columns are numpy arrays of length ``n``:

================  ==========  =====================================================
column            dtype       meaning
================  ==========  =====================================================
line              int32       1-based source line number
kind              int8        :class:`Kind` (print, travel, retract, unretract, z_move, other)
start, end        (n, 3) f8   tool-tip position before / after the move, mm
de                f8          filament fed by the move, mm (negative: retraction)
e_total           f8          cumulative ``de`` up to and including the row, mm (no G92 resets)
e_register        f8          the firmware's logical E register after the row (G92 and mode aware)
feed_mm_s         f8          commanded feed rate, mm/s
dwell_s           f8          G4 dwell time, s (0 elsewhere)
part              int32       index into ``ParsedGCode.objects`` (-1: unlabelled)
layer             int32       index into ``ParsedGCode.layers`` (-1: before the first layer mark)
feature           int32       index into ``ParsedGCode.feature_labels`` (-1: none)
width_mm          f8          ``;WIDTH:`` label in effect (nan if none)
height_mm         f8          ``;HEIGHT:`` label in effect (nan if none)
arc               int32       index into ``ParsedGCode.arcs`` for linearised arc pieces (-1 else)
code              object      the command word ("G1", "G2", "G10", "M109", "G28"...)
================  ==========  =====================================================
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from hybridfab.toolpath.features import Feature, feature_from_label


class Kind(enum.IntEnum):
    PRINT = 0       # moves and extrudes
    TRAVEL = 1      # moves in XY (maybe Z) without extrusion
    RETRACT = 2     # filament pulled back (E-only, a wipe while moving, or G10)
    UNRETRACT = 3   # filament pushed forward without motion (or G11)
    Z_MOVE = 4      # Z only, no extrusion
    OTHER = 5       # a timed non-move command: dwell, heating, homing, fan...


COLUMNS = ("line", "kind", "start", "end", "de", "e_total", "e_register", "feed_mm_s", "dwell_s", "part",
           "layer", "feature", "width_mm", "height_mm", "arc", "code")


@dataclass
class MoveTable:
    """Columnar moves (see the module docstring for the columns)."""

    line: np.ndarray
    kind: np.ndarray
    start: np.ndarray
    end: np.ndarray
    de: np.ndarray
    e_total: np.ndarray
    e_register: np.ndarray
    feed_mm_s: np.ndarray
    dwell_s: np.ndarray
    part: np.ndarray
    layer: np.ndarray
    feature: np.ndarray
    width_mm: np.ndarray
    height_mm: np.ndarray
    arc: np.ndarray
    code: np.ndarray

    def __len__(self) -> int:
        return len(self.line)

    @property
    def delta(self) -> np.ndarray:
        """(n, 3) float, mm: end - start."""
        return self.end - self.start

    @property
    def length_mm(self) -> np.ndarray:
        """(n,) float, mm: XYZ length of every row (0 for E-only and non-move rows)."""
        return np.linalg.norm(self.end - self.start, axis=1)

    @property
    def xy_length_mm(self) -> np.ndarray:
        d = self.end[:, :2] - self.start[:, :2]
        return np.hypot(d[:, 0], d[:, 1])

    @property
    def is_motion(self) -> np.ndarray:
        """(n,) bool: rows that move an axis (everything but OTHER)."""
        return self.kind != Kind.OTHER

    def select(self, mask) -> MoveTable:
        """A new table with the rows where ``mask`` (bool array or index array) holds."""
        return MoveTable(**{c: getattr(self, c)[mask] for c in COLUMNS})

    @classmethod
    def empty(cls) -> MoveTable:
        return cls.from_lists({c: [] for c in COLUMNS if c != "e_total"})

    @classmethod
    def from_lists(cls, cols: dict) -> MoveTable:
        n = len(cols["line"])

        def arr(name, dtype):
            return np.asarray(cols[name], dtype=dtype).reshape(n) if n else np.zeros(0, dtype)

        def pts(name):
            return np.asarray(cols[name], dtype=float).reshape(n, 3) if n else np.zeros((0, 3))

        de = arr("de", float)
        return cls(line=arr("line", np.int32), kind=arr("kind", np.int8), start=pts("start"),
                   end=pts("end"), de=de, e_total=np.cumsum(de),
                   e_register=arr("e_register", float), feed_mm_s=arr("feed_mm_s", float),
                   dwell_s=arr("dwell_s", float), part=arr("part", np.int32),
                   layer=arr("layer", np.int32), feature=arr("feature", np.int32),
                   width_mm=arr("width_mm", float), height_mm=arr("height_mm", float),
                   arc=arr("arc", np.int32), code=np.asarray(cols["code"], dtype=object).reshape(n))


@dataclass(frozen=True)
class GCodeWarning:
    """Something the parser did not understand (or found suspicious), with its line.

    unreadable : the line is a command the parser could not read fully (a malformed number,
        an arc without a centre): the model left it out, yet a controller may well run it
        (Marlin reads ``X300.0.1`` as X300), so nothing after it can be trusted. Other warnings
        are commands not modelled (``M999``, an unknown G-code) or odd comments.
    """

    line: int
    text: str
    message: str
    unreadable: bool = False

    def __str__(self) -> str:
        return f"line {self.line}: {self.message}: {self.text.strip()[:80]}"


@dataclass
class ObjectLabel:
    """A labelled object (part) of the file.

    name : the label as written (PrusaSlicer: ``"cube id:0 copy 0"``; Cura: the mesh name;
        M486: the ``A"..."`` name or ``"object N"``; Klipper: the ``NAME=`` value)
    scheme : "prusaslicer", "cura", "m486", "klipper" or "footprint"
    """

    name: str
    scheme: str
    source_id: int | None = None
    copy: int | None = None
    first_line: int = 0

    @property
    def base_name(self) -> str:
        """The name without PrusaSlicer's ``id:N copy M`` suffix."""
        if self.scheme == "prusaslicer" and " id:" in self.name:
            return self.name.rsplit(" id:", 1)[0]
        return self.name


@dataclass(frozen=True)
class LayerMark:
    """A layer-change label: ``;LAYER_CHANGE`` + ``;Z:`` (PrusaSlicer, ours) or ``;LAYER:`` (Cura)."""

    index: int
    line: int
    z_mm: float = float("nan")
    height_mm: float = float("nan")
    number: int | None = None      # Cura's layer number (may be negative for rafts)


@dataclass(frozen=True)
class ArcRecord:
    """An original G2/G3 move, kept next to its linearisation."""

    line: int
    clockwise: bool
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    center: tuple[float, float]
    radius_mm: float
    sweep_rad: float              # signed: negative for clockwise
    de: float
    rows: tuple[int, int]         # [first, last) rows of the MoveTable


@dataclass(frozen=True)
class Command:
    """A non-move command kept with its parameters (heating, limits, fan, dwell...)."""

    row: int
    line: int
    code: str
    params: dict = field(default_factory=dict)


@dataclass
class ParsedGCode:
    """Everything :func:`hybridfab.gcode.parser.parse_gcode` read from one program."""

    moves: MoveTable
    lines: list[str]
    warnings: list[GCodeWarning] = field(default_factory=list)
    objects: list[ObjectLabel] = field(default_factory=list)
    layers: list[LayerMark] = field(default_factory=list)
    feature_labels: list[str] = field(default_factory=list)
    arcs: list[ArcRecord] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    producer: str = "unknown"            # "prusaslicer", "cura", "hybridfab", "unknown"
    estimated_time_s: float | None = None  # the producer's own estimate, if written
    config: dict[str, str] = field(default_factory=dict)   # PrusaSlicer's configuration footer
    relative_e: bool = False             # E mode at the first extrusion
    #: (n, 3) A, B, C positions in degrees after each row, for a program with rotary words or
    #: G93 (a 5-axis RS274/NGC program; X/Y/Z are then the carriage's joints); None otherwise
    rotary_deg: np.ndarray | None = None
    #: (n,) duration of each G93 (inverse-time) feed move, s (nan elsewhere); None without G93
    move_time_s: np.ndarray | None = None

    @property
    def five_axis(self) -> bool:
        return self.rotary_deg is not None

    @property
    def unreadable(self) -> list[GCodeWarning]:
        """The commands the parser could not read fully (see :class:`GCodeWarning`)."""
        return [w for w in self.warnings if w.unreadable]

    @property
    def not_modelled(self) -> list[GCodeWarning]:
        """Lines read but not modelled: unknown commands, odd comments."""
        return [w for w in self.warnings if not w.unreadable]

    def source(self, row: int) -> str:
        """The source line of a move row."""
        return self.lines[int(self.moves.line[row]) - 1]

    def features(self) -> np.ndarray:
        """(n,) object: the :class:`Feature` of every row (``None`` where unlabelled)."""
        lut = np.array([feature_from_label(s) for s in self.feature_labels] + [None], dtype=object)
        return lut[self.moves.feature]

    def support_filament_mm(self) -> float:
        """Filament (mm) extruded under ``;TYPE:Support material`` and ``...interface``."""
        return float(sum(v for (_, label), v in self.extruded_by(part=False).items()
                         if label and label.lower().startswith("support material")))

    def extruded_by(self, *, part: bool = True, feature: bool = True) -> dict:
        """Filament (mm) extruded by print rows, keyed by (part name, feature label)."""
        m = self.moves
        sel = m.kind == Kind.PRINT
        out: dict = {}
        names = [o.name for o in self.objects] + [None]
        labels = list(self.feature_labels) + [None]
        keys = np.stack([m.part[sel] if part else np.zeros(sel.sum(), int),
                         m.feature[sel] if feature else np.zeros(sel.sum(), int)], axis=1)
        if not len(keys):
            return out
        uniq, inv = np.unique(keys, axis=0, return_inverse=True)
        sums = np.bincount(inv.ravel(), weights=m.de[sel], minlength=len(uniq))
        for (p, f), s in zip(uniq, sums):
            out[(names[p] if part else None, labels[f] if feature else None)] = float(s)
        return out

    @property
    def total_extruded_mm(self) -> float:
        m = self.moves
        return float(m.de[m.kind == Kind.PRINT].sum())


__all__ = ["Kind", "MoveTable", "GCodeWarning", "ObjectLabel", "LayerMark", "ArcRecord", "Command",
           "ParsedGCode", "Feature", "COLUMNS"]
