"""Parse any FFF G-code (ours, PrusaSlicer's, Cura's, Klipper- or M486-labelled) into moves.

``parse_gcode(text_or_lines)`` / ``parse_file(path)`` return a
:class:`~hybridfab.gcode.moves.ParsedGCode`: a columnar :class:`MoveTable` with absolute
machine positions, plus object, layer and feature labels, the original arcs, non-move commands
with their parameters, the producer's own time estimate and configuration footer, and a
warning (with its line number) for everything not understood. Nothing is dropped silently.

Modal state handled: G90/G91 (XYZ absolute/relative), M82/M83 (E), G20/G21 (inch/mm), G92
(axis and E resets, as offsets), M220/M221 (feed and flow factors), firmware retraction
G10/G11 (length from M207 or Klipper's SET_RETRACTION, default ``firmware_retract_mm``).
As in Klipper and PrusaSlicer's own G-code processor, E is relative when either G91 or M83
is in effect.

RS274/NGC 5-axis programs (hybridfab's own ``carve.gcode``): rotary words A/B/C (degrees) are
tracked per row in ``ParsedGCode.rotary_deg``; G93 inverse-time mode reads F on G1/G2/G3 as
1 / minutes for the move (the duration goes to ``ParsedGCode.move_time_s``, and the row's feed
is the speed that takes that long), and G0 is a rapid at the axes' maximum speed, as the
standard says (in a Marlin file G0 is G1). G17 selects the XY plane; arcs in G18/G19 are not
modelled and reported as unreadable.
"""

from __future__ import annotations

import gc
import math
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError, missing_file
from hybridfab.gcode.moves import (
    ArcRecord,
    Command,
    GCodeWarning,
    Kind,
    LayerMark,
    MoveTable,
    ObjectLabel,
    ParsedGCode,
)

_CODE = re.compile(r"^([GMT])(\d+(?:\.\d+)?)$")
# plain ints for the per-line loop (attribute access on an IntEnum class is slow)
_K_PRINT, _K_TRAVEL, _K_RETRACT, _K_UNRETRACT, _K_Z_MOVE = (int(Kind.PRINT), int(Kind.TRAVEL), int(Kind.RETRACT),
                                                        int(Kind.UNRETRACT), int(Kind.Z_MOVE))
_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))?")
_PRUSA_OBJ = re.compile(r"^printing object (.*?)(?: id:(\d+) copy (\d+))?\s*$")
_KLIPPER_NAME = re.compile(r"NAME=(\"[^\"]*\"|\S+)", re.IGNORECASE)
_M486_NAME = re.compile(r"A\s*\"?([^\"]*)\"?", re.IGNORECASE)
_TIME = re.compile(r"(?:(\d+)d\s*)?(?:(\d+)h\s*)?(?:(\d+)m\s*)?(?:(\d+)s)?")

#: commands understood as timed or parameter-carrying non-moves (become OTHER rows)
KNOWN_COMMANDS = frozenset("""
G4 G28 G29 G80 G81 G26 G34 G30 G31 G32 G33 G60 G61 G53 G54 G55 G56 G57 G58 G59
M0 M1 M17 M18 M84 M104 M109 M140 M190 M141 M191 M106 M107 M73 M117 M118 M201 M202 M203 M204
M205 M206 M211 M300 M400 M500 M501 M502 M503 M115 M851 M900 M907 M593 M572 M566 M600 M601 M602
M75 M76 M77 M78 M114 M155 M302 M420 M142 M217 M209 M555 M190 M113 M108 M42 M280 M3 M4 M5
M862.1 M862.2 M862.3 M862.4 M862.5 M862.6 M593 M592 M569 M350 M92 M208 M143 M570 M98 M99 M116
G17 M2 M30
""".split())

#: a G0 in G93 mode is a rapid: the planner caps this to the axes' maximum speeds
RAPID_MM_S = 1e6

#: Klipper extended commands understood (others are reported)
KLIPPER_KNOWN = frozenset("""
EXCLUDE_OBJECT_DEFINE EXCLUDE_OBJECT_START EXCLUDE_OBJECT_END EXCLUDE_OBJECT SET_PRESSURE_ADVANCE
SET_VELOCITY_LIMIT SET_RETRACTION PRINT_START START_PRINT PRINT_END END_PRINT BED_MESH_CALIBRATE
BED_MESH_PROFILE TURN_OFF_HEATERS SET_FAN_SPEED SET_HEATER_TEMPERATURE TEMPERATURE_WAIT
SET_GCODE_OFFSET RESPOND M486 SET_PRINT_STATS_INFO CLEAR_PAUSE PAUSE RESUME SAVE_GCODE_STATE
RESTORE_GCODE_STATE
""".split())

def read_gcode_text(path: str | Path) -> str:
    """The text of a G-code file; a UserError when it is missing, empty or binary."""
    p = Path(path)
    if not p.is_file():
        raise missing_file(p, "G-code file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise UserError(f"{p}: cannot read ({exc.strerror})") from None
    if not raw.strip():
        raise UserError(f"{p}: the file is empty; give a G-code file")
    text = raw.decode("utf-8", errors="replace")
    if b"\0" in raw[:65536] or text[:65536].count("\ufffd") > 0.01 * min(len(text), 65536):
        raise UserError(f"{p}: not a text G-code file (binary data); give a G-code file")
    return text


def parse_file(path: str | Path, **options) -> ParsedGCode:
    """Parse a G-code file (see :func:`parse_gcode` for the options)."""
    p = Path(path)
    parsed = parse_gcode(read_gcode_text(p), **options)
    if not np.any(parsed.moves.kind != Kind.OTHER):
        raise UserError(f"{p}: no G0/G1/G2/G3 move and no extrusion in the file; is it G-code?")
    return parsed


def warning_lines(parsed: ParsedGCode, path, limit: int = 3) -> list[str]:
    """What a command prints about the lines the parser did not understand: nothing when it
    understood everything, else a count and the first ``limit`` of them (with line numbers)."""
    w = parsed.warnings
    if not w:
        return []
    out = [f"warning: {path}: {len(w)} line(s) not understood, left out:"]
    out += [f"  {x}" for x in w[:limit]]
    if len(w) > limit:
        out.append(f"  ... and {len(w) - limit} more")
    return out


def line_numbers(warnings: list[GCodeWarning], limit: int = 5) -> str:
    """``lines 4, 7, 9`` / ``lines 4, 7, 9, 12, 15 and 3 more`` for a list of warnings."""
    nums = [str(w.line) for w in warnings[:limit]]
    more = f" and {len(warnings) - limit} more" if len(warnings) > limit else ""
    return f"line{'s' if len(warnings) > 1 else ''} {', '.join(nums)}{more}"


def refuse_unreadable(parsed: ParsedGCode, path, what: str) -> None:
    """A UserError when a command of the file could not be read fully: the model does not know
    where such a line moves the machine, while the controller would run it (Marlin reads
    ``X300.0.1`` as X300), so ``what`` (verifying, streaming...) cannot go on."""
    bad = parsed.unreadable
    if not bad:
        return
    w = bad[0]
    more = f" ({len(bad)} such lines: {line_numbers(bad)})" if len(bad) > 1 else ""
    raise UserError(f"{path}: line {w.line} cannot be read ({w.message.removesuffix(' (ignored)')}: "
                    f"{w.text.strip()[:60]!r}){more}; the controller would run it differently from the "
                    f"model, so {what} stops here: fix the line")


def _e_step(e_mm: float, relative: bool, e_pos: float) -> tuple[float, float]:
    """(extruded length, new E position) for an E word of ``e_mm`` (already in mm)."""
    if relative:
        return e_mm, e_pos + e_mm
    return e_mm - e_pos, e_mm


def parse_duration(text: str) -> float | None:
    """Seconds from PrusaSlicer's ``1d 2h 3m 4s`` format; None if it does not fit."""
    m = _TIME.fullmatch(text.strip())
    if not m or not any(m.groups()):
        return None
    d, h, mi, s = (int(g) if g else 0 for g in m.groups())
    return float(((d * 24 + h) * 60 + mi) * 60 + s)


def _words(code: str) -> dict | None:
    """Letter → float for ``G1 X1 Y.5 E-.2``; a bare letter (``G28 X``) maps to nan.

    None if a word is malformed.
    """
    toks = code.split()
    try:        # the common case, every word a letter and a number: one comprehension
        return {tok[0]: float(tok[1:]) for tok in toks[1:]}
    except ValueError:
        pass
    out = {}
    for tok in toks[1:]:
        try:
            out[tok[0]] = float(tok[1:]) if len(tok) > 1 else math.nan
        except ValueError:
            break
    else:
        return out
    # compact ("G1X1Y2") or odd spacing ("X 10"): the regex path
    head = _CODE.match(toks[0])
    rest = code[len(toks[0]):] if head else code
    found = _WORD.findall(rest)
    if _WORD.sub("", rest).strip():
        return None
    return {k: float(v) if v else math.nan for k, v in found}


def parse_gcode(source: str | Iterable[str], *, arc_tolerance_mm: float = 0.01,
                firmware_retract_mm: float = 1.0, fast: bool = True) -> ParsedGCode:
    """Parse G-code text (or an iterable of lines) into a :class:`ParsedGCode`.

    arc_tolerance_mm : maximum chord deviation of the linear pieces replacing a G2/G3 arc
    firmware_retract_mm : filament length of a G10/G11 firmware retraction unless the file
        sets it (M207 S, Klipper ``SET_RETRACTION RETRACT_LENGTH=``)
    fast : read the plain G0/G1 lines (``G1 X.. Y.. E.. F..``, the bulk of a file) with the
        compiled reader of :mod:`hybridfab.gcode._parse_kernel`, every other line line by line
        in Python; False reads every line in Python. Both give the same result, to the bit.
    """
    lines = source.splitlines() if isinstance(source, str) else [s.rstrip("\r\n") for s in source]
    # the rows are hundreds of thousands of small tuples and no cycle: the cyclic garbage
    # collector would walk them again and again while they are built
    enabled = gc.isenabled()
    gc.disable()
    try:
        parser = _Parser(arc_tolerance_mm, firmware_retract_mm)
        text = _line_bytes(lines, source if isinstance(source, str) else None) if fast else None
        return parser.run(lines) if text is None else parser.run_fast(lines, *text)
    finally:
        if enabled:
            gc.enable()


def _line_bytes(lines: list[str], text: str | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(the UTF-8 bytes of ``lines``, a ``\\n`` after each; the offset of every line and the end)
    for the compiled reader, or None when a line holds a ``\\n`` itself (lines given as an
    iterable) and the bytes would not split into the same lines.

    text : the text ``lines`` were split from, used as it is when it has one ``\\n`` per line
        and no ``\\r`` (its other line breaks, ``\\f``, ``\\x1c``, U+2028..., split a line
        in two and so change the count, but at the very end of the text, where such a
        character ends the last line: the kernel reads no byte of that kind outside a comment,
        and hands the line to Python, which reads the line as split)."""
    if not lines:
        return None
    raw = None
    if text is not None:
        raw = text.encode("utf-8", "surrogatepass")
        if not raw.endswith(b"\n"):
            raw += b"\n"
        if b"\r" in raw or raw.count(b"\n") != len(lines):
            raw = None
    if raw is None:
        raw = ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")
    buf = np.frombuffer(raw, np.uint8)
    ends = np.flatnonzero(buf == 10)
    if len(ends) != len(lines):
        return None
    starts = np.empty(len(lines) + 1, np.int64)
    starts[0] = 0
    starts[1:] = ends + 1
    return buf, starts


def _row_buffers(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty row buffers of the compiled reader for ``n`` rows: points, float and int columns."""
    from hybridfab.gcode import _parse_kernel as K

    return np.empty((2, n, 3)), np.empty((K.N_RF, n)), np.empty((K.N_RI, n), np.int32)


_COLUMNS = ("line", "kind", "start", "end", "de", "e_register", "feed_mm_s", "dwell_s", "part", "layer",
            "feature", "width_mm", "height_mm", "arc", "code")
_MOVE_WORDS = {"G1": "G1", "G01": "G1", "G0": "G0", "G00": "G0"}
_AXES = ((0, "X"), (1, "Y"), (2, "Z"))


class _Parser:
    """The modal state of one parse and one handler per command.

    :meth:`run` strips comments and line numbers and dispatches each line: G0/G1 to
    :meth:`move` (the hot path), Klipper's extended commands to :meth:`klipper`, the commands
    whose parameters are free text (M117, M118, M486) to a text handler, and every other G/M/T
    code, once its words are read, to the handler in ``_WORD_HANDLERS`` or to :meth:`known`.
    Comments go to :meth:`comment`.
    """

    def __init__(self, arc_tolerance_mm: float, firmware_retract_mm: float):
        self.arc_tolerance_mm = arc_tolerance_mm
        self.rows: list[tuple] = []       # one tuple per move-table row, in _COLUMNS order
        # rows of the compiled reader (run_fast): its buffers hold every row at its place in the
        # table (the Python rows go into the gaps at the end); how many it made, and its
        # stretches (Python rows made before, fast rows made after it)
        self.fast_p: np.ndarray | None = None
        self.fast_f: np.ndarray | None = None
        self.fast_i: np.ndarray | None = None
        self.n_fast = 0
        self.stretches: list[tuple[int, int]] = []
        self.warnings: list[GCodeWarning] = []
        self.objects: list[ObjectLabel] = []
        self.obj_by_name: dict[str, int] = {}
        self.m486_ids: dict[int, int] = {}
        self.layers: list[dict] = []
        self.feature_labels: list[str] = []
        self.feat_index: dict[str, int] = {}
        self.arcs: list[ArcRecord] = []
        self.commands: list[Command] = []
        self.config: dict[str, str] = {}
        self.producer = "unknown"
        self.estimated: float | None = None

        self.pos = [0.0, 0.0, 0.0]        # machine position
        self.off = [0.0, 0.0, 0.0]        # G92 offsets: machine = logical + off
        self.e_pos = 0.0                  # logical E register
        self.rel_xyz = False
        self.rel_e = False
        self.rel_e_first: bool | None = None
        self.unit = 1.0
        self.feed = 25.0                  # mm/s until the file sets F (Marlin's default-ish)
        self.feed_factor = 1.0
        self.flow_factor = 1.0
        self.fw_retract = float(firmware_retract_mm)
        self.fw_extra = 0.0
        self.part = -1
        self.layer = -1
        self.feat = -1
        self.width = math.nan
        self.height = math.nan
        self.in_config = False
        # RS274/NGC 5-axis state: rotary positions (A, B, C degrees), G93, the plane; rows made
        # once a rotary word or G93 appeared also get an entry (row, a, b, c, move time s)
        self.rot = [0.0, 0.0, 0.0]
        self.five_axis = False
        self.inverse_time = False
        self.plane = 17
        self.extra: list[tuple] = []
        self.move_time = math.nan

    # -- the line loop -------------------------------------------------------------------------

    def run(self, lines: list[str]) -> ParsedGCode:
        """Every line in Python (the reference reader)."""
        line = self.line
        for i, raw in enumerate(lines, 1):
            line(i, raw)
        return self.result(lines)

    def run_fast(self, lines: list[str], buf: np.ndarray, starts: np.ndarray) -> ParsedGCode:
        """The plain G0/G1 lines with the compiled reader, every other line with :meth:`line`
        (``buf``, ``starts``: :func:`_line_bytes`); the same rows as :meth:`run`.

        Between two calls of the reader its state vectors hold the position, E register, feed
        and first E mode; they come back into the attributes before a command line only: a
        comment line reads none of them (it sets labels: part, layer, feature, width, height)."""
        from hybridfab.gcode import _parse_kernel as K

        n = len(lines)
        self.fast_p, self.fast_f, self.fast_i = pts, rf, ri = _row_buffers(n)
        fst = np.empty(K.N_F)
        ist = np.empty(K.N_I, np.int64)
        scan, line = K.scan_moves, self.line
        i = 0
        in_vectors = False           # the vectors hold the motion state, the attributes not
        while i < n:
            if not (self.five_axis or self.inverse_time):
                r0 = self.n_rows()
                if r0 + n - i > rf.shape[1]:      # arcs made many rows: room for one per line left
                    pts, rf, ri = self.room(r0 + n - i + n // 8)
                if in_vectors:
                    self.labels_to(fst, ist)
                else:
                    self.state_to(fst, ist)
                i, r = scan(buf, starts, i, n, fst, ist, pts, rf, ri, r0)
                in_vectors = True
                if r > r0:
                    self.n_fast += r - r0
                    self.stretches.append((len(self.rows), self.n_fast))
                if i >= n:
                    break
            raw = lines[i]
            if in_vectors and raw.lstrip()[:1] != ";":
                self.state_from(fst, ist)
                in_vectors = False
            line(i + 1, raw)
            i += 1
            # a run of comment lines (labels, layer marks) needs no call of the reader
            while i < n and lines[i][:1] == ";":
                line(i + 1, lines[i])
                i += 1
        if in_vectors:
            self.state_from(fst, ist)
        return self.result(lines)

    def room(self, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The compiled reader's row buffers, grown to ``rows`` rows if they are shorter."""
        more = rows - self.fast_f.shape[1]
        if more > 0:
            self.fast_p, self.fast_f, self.fast_i = (np.concatenate([a, b], axis=1) for a, b in
                                                     zip((self.fast_p, self.fast_f, self.fast_i), _row_buffers(more)))
        return self.fast_p, self.fast_f, self.fast_i

    # the state vectors' layout: hybridfab.gcode._parse_kernel's F_* and I_* indices
    def state_to(self, fst: np.ndarray, ist: np.ndarray) -> None:
        """The modal state the compiled reader uses, into its vectors."""
        fst[0:3] = self.pos
        fst[3:6] = self.off
        fst[6:] = (self.e_pos, self.unit, self.feed, self.feed_factor, self.flow_factor, self.width, self.height)
        ist[:] = (self.rel_xyz, self.rel_e, -1 if self.rel_e_first is None else self.rel_e_first, self.part,
                  self.layer, self.feat)

    def labels_to(self, fst: np.ndarray, ist: np.ndarray) -> None:
        """The labels a comment may have changed, into the reader's vectors."""
        fst[11] = self.width
        fst[12] = self.height
        ist[3:] = (self.part, self.layer, self.feat)

    def state_from(self, fst: np.ndarray, ist: np.ndarray) -> None:
        """The modal state back from the compiled reader's vectors (it changes position, E
        register, feed and the first extrusion's E mode only)."""
        f = fst.tolist()
        self.pos = f[0:3]
        self.e_pos, self.feed = f[6], f[8]
        first = int(ist[2])
        self.rel_e_first = None if first < 0 else bool(first)

    def n_rows(self) -> int:
        """Rows made so far (the index of the next one)."""
        return len(self.rows) + self.n_fast

    def line(self, i: int, raw: str) -> None:
        """Read line ``i`` (1-based): strip comments and line numbers, dispatch the command."""
        line = raw.strip()
        if not line:
            return
        if line[0] == ";":
            self.comment(i, raw, line[1:])
            return
        k = line.find(";")
        code = (line[:k] if k >= 0 else line).strip()
        if "(" in code:
            code = re.sub(r"\([^)]*\)", "", code).strip()
            if not code:
                return
        if code[0] in "Nn" and code[1:2].isdigit():       # line numbers and checksums
            code = code.split(None, 1)[1] if " " in code else ""
            if "*" in code:
                code = code.split("*", 1)[0].strip()
            if not code:
                return
        word = code.split(None, 1)[0]
        word_u = word.upper()
        g = _MOVE_WORDS.get(word_u)
        if g is not None:
            self.move(i, raw, code, g)
            return
        m = _CODE.match(word_u)
        if m is None:
            self.klipper(i, raw, code, word_u)
            return
        cmd = m.group(1) + str(float(m.group(2))).removesuffix(".0")
        h = _TEXT_HANDLERS.get(cmd)
        if h is not None:
            h(self, i, raw, cmd, code[len(word):].strip())
        else:
            self.word_command(i, raw, cmd, code)

    def result(self, lines: list[str]) -> ParsedGCode:
        cols = dict(zip(_COLUMNS, zip(*self.rows))) if self.rows else {c: [] for c in _COLUMNS}
        moves = MoveTable.from_lists(cols)
        if self.n_fast:
            moves = self.merge_fast(moves)
        marks = [LayerMark(**d) for d in self.layers]
        if marks:
            marks = _fill_layer_z(marks, moves)
        rel_e = bool(self.rel_e_first) if self.rel_e_first is not None else self.rel_e
        rotary = move_time = None
        if self.five_axis:
            n = self.n_rows()
            rotary = np.zeros((n, 3))
            move_time = np.full(n, np.nan)
            if self.extra:
                ex = np.asarray(self.extra, dtype=float)
                idx = ex[:, 0].astype(np.int64)
                rotary[idx] = ex[:, 1:4]
                move_time[idx] = ex[:, 4]
        return ParsedGCode(moves=moves, lines=lines, warnings=self.warnings, objects=self.objects, layers=marks,
                           feature_labels=self.feature_labels, arcs=self.arcs, commands=self.commands,
                           producer=self.producer, estimated_time_s=self.estimated, config=self.config,
                           relative_e=rel_e, rotary_deg=rotary, move_time_s=move_time)

    def merge_fast(self, py: MoveTable) -> MoveTable:
        """The move table of the compiled reader's rows (already in place: the columns are
        views of its buffers) and the Python rows ``py``, each of those put at its index: its
        own plus the fast rows made before it."""
        from hybridfab.gcode import _parse_kernel as K

        n = len(py) + self.n_fast
        pts, rf, ri = (a[:, :n] for a in self.room(n))
        py_made = np.array([0] + [s[0] for s in self.stretches], np.int64)
        fast_made = np.array([0] + [s[1] for s in self.stretches], np.int64)
        rows = np.arange(len(py))
        py_at = rows + fast_made[np.searchsorted(py_made, rows, side="right") - 1]

        def col(out, mine):
            out[py_at] = mine
            return out

        de = col(rf[K.R_DE], py.de)
        ri[K.R_CODE, py_at] = 0
        code = np.array(["G0", "G1"], dtype=object)[ri[K.R_CODE]]
        return MoveTable(line=col(ri[K.R_LINE], py.line), kind=col(ri[K.R_KIND].astype(np.int8), py.kind),
                         start=col(pts[0], py.start), end=col(pts[1], py.end), de=de, e_total=np.cumsum(de),
                         e_register=col(rf[K.R_EREG], py.e_register), feed_mm_s=col(rf[K.R_FEED], py.feed_mm_s),
                         dwell_s=col(np.zeros(n), py.dwell_s), part=col(ri[K.R_PART], py.part),
                         layer=col(ri[K.R_LAYER], py.layer), feature=col(ri[K.R_FEAT], py.feature),
                         width_mm=col(rf[K.R_WIDTH], py.width_mm), height_mm=col(rf[K.R_HEIGHT], py.height_mm),
                         arc=col(np.full(n, -1, np.int32), py.arc), code=col(code, py.code))

    # -- shared helpers ------------------------------------------------------------------------

    def warn(self, i: int, text: str, msg: str, unreadable: bool = False) -> None:
        self.warnings.append(GCodeWarning(i, text, msg, unreadable))

    def obj(self, name: str, scheme: str, i: int, sid=None, copy=None) -> int:
        k = self.obj_by_name.get(name)
        if k is None:
            k = len(self.objects)
            self.objects.append(ObjectLabel(name=name, scheme=scheme, source_id=sid, copy=copy, first_line=i))
            self.obj_by_name[name] = k
        return k

    def add_row(self, i, kind, start, end, de, code, dwell=0.0, arc=-1) -> None:
        """One move-table row (in ``_COLUMNS`` order) with the modal labels in effect."""
        self.rows.append((i, kind, start, end, de, self.e_pos, self.feed * self.feed_factor, dwell, self.part,
                          self.layer, self.feat, self.width, self.height, arc, code))
        if self.five_axis:
            self.extra.append((self.n_rows() - 1, *self.rot, math.nan))

    def add_command(self, i, cmd, params, kind=Kind.OTHER, start=None, de=0.0, dwell=0.0) -> None:
        """A row for a non-move (or E-only) command and its :class:`Command` record."""
        k = self.n_rows()
        here = tuple(self.pos)
        self.add_row(i, kind, here if start is None else start, here, de, cmd, dwell=dwell)
        self.commands.append(Command(k, i, cmd, params))

    def e_word(self, v: float) -> float:
        """Filament fed by an E word of ``v`` (file units), flow factor applied; moves the register."""
        de, self.e_pos = _e_step(v * self.unit, self.rel_xyz or self.rel_e, self.e_pos)
        return de * self.flow_factor

    # -- G0/G1: the hot path -------------------------------------------------------------------

    def move(self, i: int, raw: str, code: str, g: str) -> None:
        w = _words(code.upper())
        if w is None or not all(map(math.isfinite, w.values())):      # a bare letter, nan, inf
            self.warn(i, raw, "malformed move (ignored)", True)
            return
        unit = self.unit
        if self.inverse_time:
            return self.move_5axis(i, raw, w, g)
        if "F" in w:
            self.feed = w["F"] * unit / 60.0
        pos = self.pos
        start = tuple(pos)
        moved = False
        rel = self.rel_xyz
        off = self.off
        for a, ax in _AXES:
            v = w.get(ax)
            if v is not None:
                moved = True
                pos[a] = pos[a] + v * unit if rel else v * unit + off[a]
        if self.five_axis or "B" in w or "C" in w or "A" in w:
            moved = self.rotary_words(w) or moved
        de = 0.0
        v = w.get("E")
        if v is not None:
            rel_e = rel or self.rel_e
            de, self.e_pos = _e_step(v * unit, rel_e, self.e_pos)
            de *= self.flow_factor
            if self.rel_e_first is None and de > 0:
                self.rel_e_first = rel_e
        elif not moved:
            return        # feed-rate only
        end = tuple(pos)
        # add_row inlined: this is the line most files are made of
        self.rows.append((i, _classify(start, end, de), start, end, de, self.e_pos, self.feed * self.feed_factor,
                          0.0, self.part, self.layer, self.feat, self.width, self.height, -1, g))
        if self.five_axis:       # G94 moves of a 5-axis program: their rotary positions too
            self.extra.append((self.n_rows() - 1, *self.rot, math.nan))

    # -- RS274/NGC 5-axis moves ----------------------------------------------------------------

    def rotary_words(self, w: dict) -> bool:
        """Track A/B/C (degrees; G91 makes them relative); True if one was given."""
        self.five_axis = True
        got = False
        for k, ax in enumerate("ABC"):
            v = w.get(ax)
            if v is not None:
                got = True
                self.rot[k] = self.rot[k] + v if self.rel_xyz else v
        return got

    def move_5axis(self, i: int, raw: str, w: dict, g: str) -> None:
        """G0/G1 in G93 mode: G1's F is 1 / minutes for this move (required on every G1, as in
        RS274/NGC); G0 is a rapid."""
        f = w.get("F")
        if g == "G1" and (f is None or not f > 0):
            self.warn(i, raw, "G1 in inverse-time mode (G93) without a positive F (ignored)", True)
            return
        pos, unit, off = self.pos, self.unit, self.off
        start = tuple(pos)
        for a, ax in _AXES:
            v = w.get(ax)
            if v is not None:
                pos[a] = pos[a] + v * unit if self.rel_xyz else v * unit + off[a]
        self.rotary_words(w)
        end = tuple(pos)
        length = math.dist(start, end)
        if g == "G1":
            t = 60.0 / f
            self.feed = length / t if length > 0 else self.feed
        else:
            t = math.nan
            self.feed = RAPID_MM_S
        self.add_row(i, _classify(start, end, 0.0), start, end, 0.0, g)
        self.extra[-1] = (*self.extra[-1][:4], t)

    def g93(self, i, raw, cmd, w) -> None:
        self.inverse_time = True
        self.five_axis = True

    def g94(self, i, raw, cmd, w) -> None:
        self.inverse_time = False

    def plane_select(self, i, raw, cmd, w) -> None:
        self.plane = int(cmd[1:])

    # -- comments ------------------------------------------------------------------------------

    def comment(self, i: int, raw: str, text: str) -> None:
        t = text.strip()
        if not t:
            return
        if self.in_config:
            if t.startswith("prusaslicer_config = end"):
                self.in_config = False
            elif " = " in t:
                k, v = t.split(" = ", 1)
                self.config[k.strip()] = v.strip()
            return
        c0 = t[0]
        if c0 == "T" and t.startswith("TYPE:"):
            label = t[5:].strip()
            k = self.feat_index.get(label)
            if k is None:
                k = self.feat_index[label] = len(self.feature_labels)
                self.feature_labels.append(label)
            self.feat = k
        elif c0 == "W" and t.startswith("WIDTH:"):
            try:
                self.width = float(t[6:])
            except ValueError:
                self.warn(i, raw, "bad ;WIDTH: value")
        elif c0 == "H" and t.startswith("HEIGHT:"):
            try:
                self.height = float(t[7:])
            except ValueError:
                self.warn(i, raw, "bad ;HEIGHT: value")
                return
            if self.layers and math.isnan(self.layers[-1]["height_mm"]):
                self.layers[-1]["height_mm"] = self.height
        elif c0 == "L" and t == "LAYER_CHANGE":
            self.new_layer(i, None)
        elif c0 == "Z" and t.startswith("Z:"):
            try:
                z = float(t[2:])
            except ValueError:
                self.warn(i, raw, "bad ;Z: value")
                return
            if self.layers and math.isnan(self.layers[-1]["z_mm"]):
                self.layers[-1]["z_mm"] = z
        elif c0 == "L" and t.startswith("LAYER:"):
            try:
                num = int(t[6:])
            except ValueError:
                self.warn(i, raw, "bad ;LAYER: value")
                return
            self.new_layer(i, num)
            self.part = -1   # Cura names the mesh again in every layer
        elif c0 == "M" and t.startswith("MESH:"):
            name = t[5:].strip()
            self.part = -1 if name == "NONMESH" else self.obj(name, "cura", i)
        elif c0 == "p" and t.startswith("printing object"):
            m = _PRUSA_OBJ.match(t)
            if m:
                sid = int(m.group(2)) if m.group(2) is not None else None
                cp = int(m.group(3)) if m.group(3) is not None else None
                self.part = self.obj(t[len("printing object "):].strip(), "prusaslicer", i, sid, cp)
        elif c0 == "s" and t.startswith("stop printing object"):
            self.part = -1
        elif c0 == "e" and t.startswith("estimated printing time (normal mode)"):
            self.estimated = parse_duration(t.split("=", 1)[-1])
        elif c0 == "T" and t.startswith("TIME:") and self.producer == "cura":
            try:
                self.estimated = float(t[5:])
            except ValueError:
                pass
        elif t.startswith("prusaslicer_config = begin"):
            self.in_config = True
        elif i <= 5 and self.producer == "unknown":
            low = t.lower()
            if "prusaslicer" in low or "superslicer" in low or "orcaslicer" in low:
                self.producer = "prusaslicer"
            elif "cura" in low or low.startswith("flavor:"):
                self.producer = "cura"
            elif "hybridfab" in low:
                self.producer = "hybridfab"

    def new_layer(self, i: int, number: int | None) -> None:
        self.layers.append({"index": len(self.layers), "line": i, "z_mm": math.nan, "height_mm": math.nan,
                            "number": number})
        self.layer = len(self.layers) - 1

    # -- Klipper's extended commands -----------------------------------------------------------

    def klipper(self, i: int, raw: str, code: str, word_u: str) -> None:
        if word_u == "EXCLUDE_OBJECT_DEFINE":
            mm = _KLIPPER_NAME.search(code)
            if mm:
                self.obj(mm.group(1).strip('"'), "klipper", i)
        elif word_u == "EXCLUDE_OBJECT_START":
            mm = _KLIPPER_NAME.search(code)
            if mm:
                self.part = self.obj(mm.group(1).strip('"'), "klipper", i)
        elif word_u == "EXCLUDE_OBJECT_END":
            self.part = -1
        elif word_u == "SET_RETRACTION":
            for key, val in re.findall(r"(\w+)=([-+.\d]+)", code):
                if key.upper() == "RETRACT_LENGTH":
                    self.fw_retract = float(val)
                elif key.upper() == "UNRETRACT_EXTRA_LENGTH":
                    self.fw_extra = float(val)
        elif word_u in KLIPPER_KNOWN:
            self.add_command(i, word_u, {kk.upper(): v for kk, v in re.findall(r"(\w+)=(\S+)", code)})
        else:
            self.warn(i, raw, f"unknown command {word_u[:40]} (not executed by the model)")

    # -- commands with free-text parameters ----------------------------------------------------

    def message(self, i: int, raw: str, cmd: str, rest: str) -> None:
        """M117/M118: the text is the parameter."""
        self.add_command(i, cmd, {"text": rest})

    def m486(self, i: int, raw: str, cmd: str, rest: str) -> None:
        """M486 object labels: S selects (S-1: none), A names the selected object."""
        mS = re.search(r"S\s*(-?\d+)", rest, re.IGNORECASE)
        mA = _M486_NAME.search(rest) if re.search(r"(^|\s)A", rest, re.IGNORECASE) else None
        if mS:
            sid = int(mS.group(1))
            if sid < 0:
                self.part = -1
            else:
                if sid not in self.m486_ids:
                    name = mA.group(1).strip() if mA else f"object {sid}"
                    self.m486_ids[sid] = self.obj(name, "m486", i, sid)
                self.part = self.m486_ids[sid]
        elif mA and self.part >= 0:
            name = mA.group(1).strip()
            if name not in self.obj_by_name:
                old = self.objects[self.part]
                del self.obj_by_name[old.name]
                old.name = name
                self.obj_by_name[name] = self.part
        elif not re.search(r"[TUP]", rest, re.IGNORECASE):
            self.warn(i, raw, "M486 without S, A, T, U or P")

    # -- G/M/T codes with letter words ---------------------------------------------------------

    def word_command(self, i: int, raw: str, cmd: str, code: str) -> None:
        w = _words(code.upper())
        if w is None or any(map(math.isinf, w.values())):      # (a bare letter is nan: G28 X)
            self.warn(i, raw, f"malformed {cmd} command (ignored)", True)
            return
        h = _WORD_HANDLERS.get(cmd)
        if h is not None:
            h(self, i, raw, cmd, w)
        elif cmd in KNOWN_COMMANDS or (cmd[0] == "T" and cmd[1:].isdigit()):
            self.known(i, raw, cmd, w)
        else:
            self.warn(i, raw, f"unknown command {cmd} (not executed by the model)")

    def known(self, i, raw, cmd, w) -> None:
        """A command understood as a timed or parameter-carrying non-move: an OTHER row."""
        self.add_command(i, cmd, w)

    def arc(self, i, raw, cmd, w) -> None:
        """G2/G3: linear pieces sharing the line number, and an :class:`ArcRecord`."""
        if self.plane != 17 or self.inverse_time or self.five_axis and {"A", "B", "C"} & w.keys():
            self.warn(i, raw, f"{cmd} outside the XY plane, with rotary axes or in G93 mode is not modelled "
                              f"(ignored)", True)
            return
        r = _arc(i, raw, cmd, w, self.pos, self.off, self.unit, self.rel_xyz, self.arc_tolerance_mm, self.warn)
        if r is None:
            return
        if "F" in w:
            self.feed = w["F"] * self.unit / 60.0
        pts, end, (cx, cy, rad, sweep) = r
        v = w.get("E")
        de = self.e_word(v) if v is not None else 0.0
        start = tuple(self.pos)
        seg = np.linalg.norm(np.diff(np.vstack([start, pts]), axis=0), axis=1)
        total = float(seg.sum()) or 1.0
        first = self.n_rows()
        prev = start
        n_arc = len(self.arcs)
        for p, s in zip(pts, seg):
            q = (float(p[0]), float(p[1]), float(p[2]))
            d = de * s / total
            self.add_row(i, _classify(prev, q, d), prev, q, d, cmd, arc=n_arc)
            prev = q
        self.pos[0], self.pos[1], self.pos[2] = end
        self.arcs.append(ArcRecord(line=i, clockwise=cmd == "G2", start=start, end=tuple(end),
                                   center=(cx, cy), radius_mm=rad, sweep_rad=sweep, de=de,
                                   rows=(first, self.n_rows())))

    def g90(self, i, raw, cmd, w) -> None:
        self.rel_xyz = False

    def g91(self, i, raw, cmd, w) -> None:
        self.rel_xyz = True

    def m82(self, i, raw, cmd, w) -> None:
        self.rel_e = False

    def m83(self, i, raw, cmd, w) -> None:
        self.rel_e = True

    def g20(self, i, raw, cmd, w) -> None:
        self.unit = 25.4

    def g21(self, i, raw, cmd, w) -> None:
        self.unit = 1.0

    def g92(self, i, raw, cmd, w) -> None:
        """Set positions: offsets for X/Y/Z, the register for E; bare G92 zeroes all."""
        pos, unit = self.pos, self.unit
        if not w:
            self.off = [pos[0], pos[1], pos[2]]
            self.e_pos = 0.0
        for a, ax in _AXES:
            if ax in w:
                self.off[a] = pos[a] - w[ax] * unit
        if "E" in w:
            self.e_pos = w["E"] * unit

    def m220(self, i, raw, cmd, w) -> None:
        if "S" in w:
            self.feed_factor = w["S"] / 100.0

    def m221(self, i, raw, cmd, w) -> None:
        if "S" in w:
            self.flow_factor = w["S"] / 100.0

    def m207(self, i, raw, cmd, w) -> None:
        if "S" in w:
            self.fw_retract = w["S"] * self.unit

    def firmware_retract(self, i, raw, cmd, w) -> None:
        """G10/G11 without P or L: a firmware retraction; with them (tool offsets) a known command."""
        if {"P", "L"} & w.keys():
            self.known(i, raw, cmd, w)
            return
        de = -self.fw_retract if cmd == "G10" else self.fw_retract + self.fw_extra
        self.add_command(i, cmd, {"length_mm": abs(de)}, kind=Kind.RETRACT if cmd == "G10" else Kind.UNRETRACT,
                         de=de)

    def g28(self, i, raw, cmd, w) -> None:
        """Home the named axes (all without one): position and offset 0."""
        start = tuple(self.pos)
        axes = [a for a, ax in enumerate("XYZ") if ax in w] or [0, 1, 2]
        for a in axes:
            self.pos[a] = 0.0
            self.off[a] = 0.0
        self.add_command(i, cmd, w, start=start)

    def g4(self, i, raw, cmd, w) -> None:
        self.add_command(i, cmd, w, dwell=w.get("S", 0.0) + w.get("P", 0.0) / 1000.0)


_TEXT_HANDLERS = {"M117": _Parser.message, "M118": _Parser.message, "M486": _Parser.m486}
_WORD_HANDLERS = {
    "G2": _Parser.arc, "G3": _Parser.arc, "G90": _Parser.g90, "G91": _Parser.g91, "M82": _Parser.m82,
    "M83": _Parser.m83, "G20": _Parser.g20, "G21": _Parser.g21, "G92": _Parser.g92, "M220": _Parser.m220,
    "M221": _Parser.m221, "M207": _Parser.m207, "G10": _Parser.firmware_retract, "G11": _Parser.firmware_retract,
    "G28": _Parser.g28, "G4": _Parser.g4, "G93": _Parser.g93, "G94": _Parser.g94, "G17": _Parser.plane_select,
    "G18": _Parser.plane_select, "G19": _Parser.plane_select,
}


def _classify(start, end, de) -> int:
    if de > 1e-9:
        if end[0] != start[0] or end[1] != start[1] or end[2] != start[2]:
            return _K_PRINT
        return _K_UNRETRACT
    if de < -1e-9:
        return _K_RETRACT
    if end[0] != start[0] or end[1] != start[1]:
        return _K_TRAVEL
    if end[2] != start[2]:
        return _K_Z_MOVE
    return _K_TRAVEL


def _arc(i, raw, cmd, w, pos, off, unit, rel_xyz, tol, warn):
    """Linearise a G2/G3: ((k, 3) piece end points, end position, (cx, cy, r, sweep)) or None."""
    sx, sy, sz = pos
    ex = sx + w["X"] * unit if rel_xyz and "X" in w else (w["X"] * unit + off[0] if "X" in w else sx)
    ey = sy + w["Y"] * unit if rel_xyz and "Y" in w else (w["Y"] * unit + off[1] if "Y" in w else sy)
    ez = sz + w["Z"] * unit if rel_xyz and "Z" in w else (w["Z"] * unit + off[2] if "Z" in w else sz)
    if not all(map(math.isfinite, (sx, sy, sz, ex, ey, ez, *w.values()))):
        warn(i, raw, f"{cmd} with a missing or infinite number (ignored)", True)
        return None
    cw = cmd == "G2"
    if "I" in w or "J" in w:
        cx, cy = sx + w.get("I", 0.0) * unit, sy + w.get("J", 0.0) * unit
        r = math.hypot(sx - cx, sy - cy)
        r_end = math.hypot(ex - cx, ey - cy)
        if r <= 1e-9:
            warn(i, raw, f"{cmd} with zero radius (ignored)", True)
            return None
        if abs(r - r_end) > max(0.05, 1e-3 * r):
            warn(i, raw, f"{cmd} end point is {abs(r - r_end):.3f} mm off the circle")
    elif "R" in w:
        r = w["R"] * unit
        dx, dy = ex - sx, ey - sy
        d = math.hypot(dx, dy)
        if d <= 1e-9 or abs(r) * 2 < d - 1e-9:
            warn(i, raw, f"{cmd} R form with an impossible radius (ignored)", True)
            return None
        h = math.sqrt(max(r * r - d * d / 4, 0.0))
        mx, my = (sx + ex) / 2, (sy + ey) / 2
        # centre to the right of the chord for a short clockwise arc; R < 0 asks for the long arc
        sgn = (1 if cw else -1) * (1 if r > 0 else -1)
        cx, cy = mx + sgn * h * dy / d, my - sgn * h * dx / d
        r = abs(r)
    else:
        warn(i, raw, f"{cmd} without I/J or R (ignored)", True)
        return None
    a0 = math.atan2(sy - cy, sx - cx)
    a1 = math.atan2(ey - cy, ex - cx)
    sweep = a1 - a0
    if cw:
        if sweep >= -1e-12:
            sweep -= 2 * math.pi
    else:
        if sweep <= 1e-12:
            sweep += 2 * math.pi
    full = abs(ex - sx) < 1e-9 and abs(ey - sy) < 1e-9
    if not full and abs(abs(sweep) - 2 * math.pi) < 1e-9:
        sweep = 0.0
    step = 2 * math.acos(max(-1.0, 1 - tol / r)) if tol < r else math.pi / 2
    n = max(1, math.ceil(abs(sweep) / max(step, 1e-6)))
    t = np.arange(1, n + 1) / n
    ang = a0 + sweep * t
    pts = np.c_[cx + r * np.cos(ang), cy + r * np.sin(ang), sz + (ez - sz) * t]
    pts[-1] = (ex, ey, ez)
    return pts, (ex, ey, ez), (cx, cy, r, sweep)


def _fill_layer_z(marks: list[LayerMark], moves: MoveTable) -> list[LayerMark]:
    """Cura's ;LAYER: marks carry no Z: take the Z of the layer's first print move."""
    if not any(math.isnan(mk.z_mm) for mk in marks):
        return marks
    sel = np.flatnonzero((moves.kind == Kind.PRINT) & (moves.layer >= 0))
    first = {}
    for r in sel[::-1]:
        first[int(moves.layer[r])] = float(moves.end[r, 2])
    out = []
    for mk in marks:
        if math.isnan(mk.z_mm) and mk.index in first:
            mk = LayerMark(index=mk.index, line=mk.line, z_mm=first[mk.index], height_mm=mk.height_mm,
                           number=mk.number)
        out.append(mk)
    return out
