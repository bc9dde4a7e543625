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
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError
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
""".split())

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
        raise UserError(f"G-code file {str(p)!r} not found")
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
    out = {}
    toks = code.split()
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
                firmware_retract_mm: float = 1.0) -> ParsedGCode:
    """Parse G-code text (or an iterable of lines) into a :class:`ParsedGCode`.

    arc_tolerance_mm : maximum chord deviation of the linear pieces replacing a G2/G3 arc
    firmware_retract_mm : filament length of a G10/G11 firmware retraction unless the file
        sets it (M207 S, Klipper ``SET_RETRACTION RETRACT_LENGTH=``)
    """
    lines = source.splitlines() if isinstance(source, str) else [s.rstrip("\r\n") for s in source]
    cols: dict[str, list] = {c: [] for c in ("line", "kind", "start", "end", "de", "e_register", "feed_mm_s",
                                             "dwell_s", "part", "layer", "feature", "width_mm",
                                             "height_mm", "arc", "code")}
    c_line, c_kind, c_start, c_end = cols["line"], cols["kind"], cols["start"], cols["end"]
    c_de, c_feed, c_dwell, c_part = cols["de"], cols["feed_mm_s"], cols["dwell_s"], cols["part"]
    c_layer, c_feat, c_w, c_h = cols["layer"], cols["feature"], cols["width_mm"], cols["height_mm"]
    c_arc, c_code, c_ereg = cols["arc"], cols["code"], cols["e_register"]

    warnings: list[GCodeWarning] = []
    objects: list[ObjectLabel] = []
    obj_by_name: dict[str, int] = {}
    m486_ids: dict[int, int] = {}
    layers: list[dict] = []
    feature_labels: list[str] = []
    feat_index: dict[str, int] = {}
    arcs: list[ArcRecord] = []
    commands: list[Command] = []
    config: dict[str, str] = {}
    producer = "unknown"
    estimated: float | None = None

    pos = [0.0, 0.0, 0.0]        # machine position
    off = [0.0, 0.0, 0.0]        # G92 offsets: machine = logical + off
    e_pos = 0.0                  # logical E register
    rel_xyz = False
    rel_e = False
    rel_e_first: bool | None = None
    unit = 1.0
    feed = 25.0                  # mm/s until the file sets F (Marlin's default-ish)
    feed_factor = 1.0
    flow_factor = 1.0
    fw_retract = float(firmware_retract_mm)
    fw_extra = 0.0
    part = -1
    layer = -1
    feat = -1
    width = math.nan
    height = math.nan
    in_config = False

    def warn(i, text, msg):
        warnings.append(GCodeWarning(i, text, msg))

    def obj(name, scheme, i, sid=None, copy=None):
        k = obj_by_name.get(name)
        if k is None:
            k = len(objects)
            objects.append(ObjectLabel(name=name, scheme=scheme, source_id=sid, copy=copy, first_line=i))
            obj_by_name[name] = k
        return k

    def add_row(i, kind, start, end, de, code, dwell=0.0, arc=-1):
        c_line.append(i)
        c_kind.append(kind)
        c_start.append(start)
        c_end.append(end)
        c_de.append(de)
        c_ereg.append(e_pos)
        c_feed.append(feed * feed_factor)
        c_dwell.append(dwell)
        c_part.append(part)
        c_layer.append(layer)
        c_feat.append(feat)
        c_w.append(width)
        c_h.append(height)
        c_arc.append(arc)
        c_code.append(code)

    def classify(start, end, de):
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

    def comment(i, raw, text):
        nonlocal producer, estimated, part, layer, feat, width, height, in_config
        t = text.strip()
        if not t:
            return
        if in_config:
            if t.startswith("prusaslicer_config = end"):
                in_config = False
            elif " = " in t:
                k, v = t.split(" = ", 1)
                config[k.strip()] = v.strip()
            return
        c0 = t[0]
        if c0 == "T" and t.startswith("TYPE:"):
            label = t[5:].strip()
            k = feat_index.get(label)
            if k is None:
                k = feat_index[label] = len(feature_labels)
                feature_labels.append(label)
            feat = k
        elif c0 == "W" and t.startswith("WIDTH:"):
            try:
                width = float(t[6:])
            except ValueError:
                warn(i, raw, "bad ;WIDTH: value")
        elif c0 == "H" and t.startswith("HEIGHT:"):
            try:
                height = float(t[7:])
            except ValueError:
                warn(i, raw, "bad ;HEIGHT: value")
                return
            if layers and math.isnan(layers[-1]["height_mm"]):
                layers[-1]["height_mm"] = height
        elif c0 == "L" and t == "LAYER_CHANGE":
            layers.append({"index": len(layers), "line": i, "z_mm": math.nan, "height_mm": math.nan,
                           "number": None})
            layer = len(layers) - 1
        elif c0 == "Z" and t.startswith("Z:"):
            try:
                z = float(t[2:])
            except ValueError:
                warn(i, raw, "bad ;Z: value")
                return
            if layers and math.isnan(layers[-1]["z_mm"]):
                layers[-1]["z_mm"] = z
        elif c0 == "L" and t.startswith("LAYER:"):
            try:
                num = int(t[6:])
            except ValueError:
                warn(i, raw, "bad ;LAYER: value")
                return
            layers.append({"index": len(layers), "line": i, "z_mm": math.nan, "height_mm": math.nan,
                           "number": num})
            layer = len(layers) - 1
            part = -1   # Cura names the mesh again in every layer
        elif c0 == "M" and t.startswith("MESH:"):
            name = t[5:].strip()
            part = -1 if name == "NONMESH" else obj(name, "cura", i)
        elif c0 == "p" and t.startswith("printing object"):
            m = _PRUSA_OBJ.match(t)
            if m:
                sid = int(m.group(2)) if m.group(2) is not None else None
                cp = int(m.group(3)) if m.group(3) is not None else None
                part = obj(t[len("printing object "):].strip(), "prusaslicer", i, sid, cp)
        elif c0 == "s" and t.startswith("stop printing object"):
            part = -1
        elif c0 == "e" and t.startswith("estimated printing time (normal mode)"):
            estimated = parse_duration(t.split("=", 1)[-1])
        elif c0 == "T" and t.startswith("TIME:") and producer == "cura":
            try:
                estimated = float(t[5:])
            except ValueError:
                pass
        elif t.startswith("prusaslicer_config = begin"):
            in_config = True
        elif i <= 5 and producer == "unknown":
            low = t.lower()
            if "prusaslicer" in low or "superslicer" in low or "orcaslicer" in low:
                producer = "prusaslicer"
            elif "cura" in low or low.startswith("flavor:"):
                producer = "cura"
            elif "hybridfab" in low:
                producer = "hybridfab"

    for i, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line:
            continue
        if line[0] == ";":
            comment(i, raw, line[1:])
            continue
        k = line.find(";")
        code = (line[:k] if k >= 0 else line).strip()
        if "(" in code:
            code = re.sub(r"\([^)]*\)", "", code).strip()
            if not code:
                continue
        if code[0] in "Nn" and code[1:2].isdigit():       # line numbers and checksums
            code = code.split(None, 1)[1] if " " in code else ""
            if "*" in code:
                code = code.split("*", 1)[0].strip()
            if not code:
                continue
        word = code.split(None, 1)[0]
        word_u = word.upper()
        if word_u in ("G1", "G0", "G01", "G00"):
            w = _words(code.upper())
            if w is None or any(v != v for v in w.values()):
                warn(i, raw, "malformed move (ignored)")
                continue
            if "F" in w:
                feed = w["F"] * unit / 60.0
            start = tuple(pos)
            moved = False
            for a, ax in ((0, "X"), (1, "Y"), (2, "Z")):
                v = w.get(ax)
                if v is not None:
                    moved = True
                    pos[a] = pos[a] + v * unit if rel_xyz else v * unit + off[a]
            de = 0.0
            v = w.get("E")
            if v is not None:
                de, e_pos = _e_step(v * unit, rel_xyz or rel_e, e_pos)
                de *= flow_factor
                if rel_e_first is None and de > 0:
                    rel_e_first = rel_xyz or rel_e
            if not moved and v is None:
                continue        # feed-rate only
            end = tuple(pos)
            add_row(i, classify(start, end, de), start, end, de, "G1" if word_u in ("G1", "G01") else "G0")
            continue
        m = _CODE.match(word_u)
        if m is None:
            if word_u == "EXCLUDE_OBJECT_DEFINE":
                mm = _KLIPPER_NAME.search(code)
                if mm:
                    obj(mm.group(1).strip('"'), "klipper", i)
            elif word_u == "EXCLUDE_OBJECT_START":
                mm = _KLIPPER_NAME.search(code)
                if mm:
                    part = obj(mm.group(1).strip('"'), "klipper", i)
            elif word_u == "EXCLUDE_OBJECT_END":
                part = -1
            elif word_u == "SET_RETRACTION":
                for key, val in re.findall(r"(\w+)=([-+.\d]+)", code):
                    if key.upper() == "RETRACT_LENGTH":
                        fw_retract = float(val)
                    elif key.upper() == "UNRETRACT_EXTRA_LENGTH":
                        fw_extra = float(val)
            elif word_u in KLIPPER_KNOWN:
                k = len(c_line)
                add_row(i, Kind.OTHER, tuple(pos), tuple(pos), 0.0, word_u)
                commands.append(Command(k, i, word_u, {kk.upper(): v for kk, v in
                                                       re.findall(r"(\w+)=(\S+)", code)}))
            else:
                warn(i, raw, f"unknown command {word_u[:40]} (not executed by the model)")
            continue
        cmd = m.group(1) + str(float(m.group(2))).removesuffix(".0")
        if cmd in ("M117", "M118"):
            k = len(c_line)
            add_row(i, Kind.OTHER, tuple(pos), tuple(pos), 0.0, cmd)
            commands.append(Command(k, i, cmd, {"text": code[len(word):].strip()}))
            continue
        if cmd == "M486":
            rest = code[len(word):].strip()
            mS = re.search(r"S\s*(-?\d+)", rest, re.IGNORECASE)
            mA = _M486_NAME.search(rest) if re.search(r"(^|\s)A", rest, re.IGNORECASE) else None
            if mS:
                sid = int(mS.group(1))
                if sid < 0:
                    part = -1
                else:
                    if sid not in m486_ids:
                        name = mA.group(1).strip() if mA else f"object {sid}"
                        m486_ids[sid] = obj(name, "m486", i, sid)
                    part = m486_ids[sid]
            elif mA and part >= 0:
                name = mA.group(1).strip()
                if name not in obj_by_name:
                    old = objects[part]
                    del obj_by_name[old.name]
                    old.name = name
                    obj_by_name[name] = part
            elif not re.search(r"[TUP]", rest, re.IGNORECASE):
                warn(i, raw, "M486 without S, A, T, U or P")
            continue
        w = _words(code.upper())
        if w is None:
            warn(i, raw, f"malformed {cmd} command (ignored)")
            continue
        if cmd in ("G2", "G3"):
            r = _arc(i, raw, cmd, w, pos, off, unit, rel_xyz, arc_tolerance_mm, warn)
            if r is None:
                continue
            if "F" in w:
                feed = w["F"] * unit / 60.0
            pts, end, (cx, cy, rad, sweep) = r
            de = 0.0
            v = w.get("E")
            if v is not None:
                de, e_pos = _e_step(v * unit, rel_xyz or rel_e, e_pos)
                de *= flow_factor
            start = tuple(pos)
            seg = np.linalg.norm(np.diff(np.vstack([start, pts]), axis=0), axis=1)
            total = float(seg.sum()) or 1.0
            first = len(c_line)
            prev = start
            for p, s in zip(pts, seg):
                q = (float(p[0]), float(p[1]), float(p[2]))
                d = de * s / total
                add_row(i, classify(prev, q, d), prev, q, d, cmd, arc=len(arcs))
                prev = q
            pos[0], pos[1], pos[2] = end
            arcs.append(ArcRecord(line=i, clockwise=cmd == "G2", start=start, end=tuple(end),
                                  center=(cx, cy), radius_mm=rad, sweep_rad=sweep, de=de,
                                  rows=(first, len(c_line))))
            continue
        if cmd == "G90":
            rel_xyz = False
        elif cmd == "G91":
            rel_xyz = True
        elif cmd == "M82":
            rel_e = False
        elif cmd == "M83":
            rel_e = True
        elif cmd == "G20":
            unit = 25.4
        elif cmd == "G21":
            unit = 1.0
        elif cmd == "G92":
            if not w:
                off = [pos[0], pos[1], pos[2]]
                e_pos = 0.0
            for a, ax in ((0, "X"), (1, "Y"), (2, "Z")):
                if ax in w:
                    off[a] = pos[a] - w[ax] * unit
            if "E" in w:
                e_pos = w["E"] * unit
        elif cmd == "M220":
            if "S" in w:
                feed_factor = w["S"] / 100.0
        elif cmd == "M221":
            if "S" in w:
                flow_factor = w["S"] / 100.0
        elif cmd == "M207":
            if "S" in w:
                fw_retract = w["S"] * unit
        elif cmd in ("G10", "G11") and not ({"P", "L"} & w.keys()):
            de = -fw_retract if cmd == "G10" else fw_retract + fw_extra
            k = len(c_line)
            add_row(i, Kind.RETRACT if cmd == "G10" else Kind.UNRETRACT, tuple(pos), tuple(pos), de, cmd)
            commands.append(Command(k, i, cmd, {"length_mm": abs(de)}))
        elif cmd == "G28":
            start = tuple(pos)
            axes = [a for a, ax in enumerate("XYZ") if ax in w] or [0, 1, 2]
            for a in axes:
                pos[a] = 0.0
                off[a] = 0.0
            k = len(c_line)
            add_row(i, Kind.OTHER, start, tuple(pos), 0.0, cmd)
            commands.append(Command(k, i, cmd, w))
        elif cmd == "G4":
            dwell = w.get("S", 0.0) + w.get("P", 0.0) / 1000.0
            k = len(c_line)
            add_row(i, Kind.OTHER, tuple(pos), tuple(pos), 0.0, cmd, dwell=dwell)
            commands.append(Command(k, i, cmd, w))
        elif cmd in KNOWN_COMMANDS or (cmd[0] == "T" and cmd[1:].isdigit()) or cmd in ("G10", "G11"):
            k = len(c_line)
            add_row(i, Kind.OTHER, tuple(pos), tuple(pos), 0.0, cmd)
            commands.append(Command(k, i, cmd, w))
        else:
            warn(i, raw, f"unknown command {cmd} (not executed by the model)")

    moves = MoveTable.from_lists(cols)
    marks = [LayerMark(**d) for d in layers]
    if marks:
        marks = _fill_layer_z(marks, moves)
    return ParsedGCode(moves=moves, lines=lines, warnings=warnings, objects=objects, layers=marks,
                       feature_labels=feature_labels, arcs=arcs, commands=commands, producer=producer,
                       estimated_time_s=estimated, config=config,
                       relative_e=bool(rel_e_first) if rel_e_first is not None else rel_e)


def _arc(i, raw, cmd, w, pos, off, unit, rel_xyz, tol, warn):
    """Linearise a G2/G3: ((k, 3) piece end points, end position, (cx, cy, r, sweep)) or None."""
    sx, sy, sz = pos
    ex = sx + w["X"] * unit if rel_xyz and "X" in w else (w["X"] * unit + off[0] if "X" in w else sx)
    ey = sy + w["Y"] * unit if rel_xyz and "Y" in w else (w["Y"] * unit + off[1] if "Y" in w else sy)
    ez = sz + w["Z"] * unit if rel_xyz and "Z" in w else (w["Z"] * unit + off[2] if "Z" in w else sz)
    cw = cmd == "G2"
    if "I" in w or "J" in w:
        cx, cy = sx + w.get("I", 0.0) * unit, sy + w.get("J", 0.0) * unit
        r = math.hypot(sx - cx, sy - cy)
        r_end = math.hypot(ex - cx, ey - cy)
        if r <= 1e-9:
            warn(i, raw, f"{cmd} with zero radius (ignored)")
            return None
        if abs(r - r_end) > max(0.05, 1e-3 * r):
            warn(i, raw, f"{cmd} end point is {abs(r - r_end):.3f} mm off the circle")
    elif "R" in w:
        r = w["R"] * unit
        dx, dy = ex - sx, ey - sy
        d = math.hypot(dx, dy)
        if d <= 1e-9 or abs(r) * 2 < d - 1e-9:
            warn(i, raw, f"{cmd} R form with an impossible radius (ignored)")
            return None
        h = math.sqrt(max(r * r - d * d / 4, 0.0))
        mx, my = (sx + ex) / 2, (sy + ey) / 2
        # centre to the right of the chord for a short clockwise arc; R < 0 asks for the long arc
        sgn = (1 if cw else -1) * (1 if r > 0 else -1)
        cx, cy = mx + sgn * h * dy / d, my - sgn * h * dx / d
        r = abs(r)
    else:
        warn(i, raw, f"{cmd} without I/J or R (ignored)")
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
