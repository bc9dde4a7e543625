"""An independent G-code verifier: it reads any FFF G-code (ours, PrusaSlicer's, Cura's) and
checks every move against the machine, without trusting the planner that made it.

What it tracks: a height map of the bed (cells of ``cell_mm``), raised by every extruding move
to the nozzle height of that move (the top of the bead), in file order. Optionally, part
footprints from a plan (``layout.json`` / ``plan.json``): once a part has material at height h,
its whole footprint counts as printed up to h (a part is a prism of its outline, which is what
the planner assumes, and covers sparse infill the beads miss).

What it checks, each violation with its line number:

``soft_limit``
    every motion inside the machine's soft limits (``Machine.limits``);
``outside_bed``
    every extruding move (purge lines included) inside the bed;
``head_collision``
    no head box (``Machine.head.boxes``: heater block, carriage, gantry beam spanning X) swept
    along a move comes below the printed height of material it passes over; a box spanning X
    covers its band ``y_min..y_max`` around the nozzle at every X, not the whole bed (a tall
    part outside the band is no obstacle to the gantry);
``travel_through_part``
    the nozzle tip itself never moves through printed material;
``extrusion``
    extrusion sane: no printing while retracted (retracts balanced by unretracts), no
    cross-section beyond a few nozzle widths, no retraction longer than ``max_retract_mm``.

Order matters: a move is checked against the material printed by earlier blocks. The file is
cut into blocks at every change of labelled part, layer or printing height; material printed
inside the current block is not an obstacle for that block (a nozzle never collides with the
layer it is printing). The resolution is one cell: features closer than ``cell_mm`` to a box's
edge are not told apart.
"""


import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError
from hybridfab.gcode.checks import (  # noqa: F401
    HEIGHT_TOL_MM,
    LIMIT_TOL_MM,
    Violation,
    _match_label,
    check_collisions,
    check_extrusion,
    check_limits,
)
from hybridfab.gcode.heightmap import _dilate, _Dilations, _Grid, _window_max  # noqa: F401
from hybridfab.gcode.moves import Kind, ParsedGCode
from hybridfab.gcode.overhang import BRIDGE_MAX_SPAN_MM, OverhangReport, check_overhangs
from hybridfab.machine import Machine


@dataclass
class Verdict:
    """The verifier's answer: ``ok`` when no violation was found."""

    violations: list[Violation] = field(default_factory=list)
    moves_checked: int = 0
    blocks: int = 0
    max_height_mm: float = 0.0
    truncated: bool = False     # more violations than ``max_violations`` were found
    counts: dict = field(default_factory=dict)
    #: line numbers of commands read but not modelled (M999, an unknown G-code): not checked
    not_checked: list[int] = field(default_factory=list)
    #: what the check covered when it is not the whole FFF check (a 5-axis program)
    notes: list[str] = field(default_factory=list)
    overhangs: OverhangReport | None = None     # None: the overhang check was not run
    #: CPU seconds of each check (limits, extrusion, collisions, overhangs); not part of the answer
    cpu_s: dict = field(default_factory=dict, compare=False)

    @property
    def ok(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict:
        return {"ok": self.ok, "moves_checked": self.moves_checked, "blocks": self.blocks,
                "max_height_mm": self.max_height_mm, "counts": dict(self.counts),
                "truncated": self.truncated, "not_checked_lines": list(self.not_checked),
                "notes": list(self.notes),
                "violations": [{"line": v.line, "kind": v.kind, "message": v.message}
                               for v in self.violations],
                "overhangs": self.overhangs.to_dict() if self.overhangs is not None else None}

    def summary(self) -> str:
        if self.ok:
            text = (f"OK: {self.moves_checked} moves in {self.blocks} blocks checked, no violation "
                    f"(printed height up to {self.max_height_mm:.2f} mm)")
        else:
            kinds = ", ".join(f"{k} {n}" for k, n in sorted(self.counts.items()))
            text = f"FAILED: {sum(self.counts.values())} violation(s) ({kinds})"
        return text + "".join(f"; {n}" for n in self.notes) + self.not_checked_text()

    def not_checked_text(self) -> str:
        """``; NOT CHECKED: 2 line(s) not understood (lines 4, 9)`` or nothing."""
        n = self.not_checked
        if not n:
            return ""
        first = ", ".join(str(k) for k in n[:5]) + (f" and {len(n) - 5} more" if len(n) > 5 else "")
        return f"; NOT CHECKED: {len(n)} line(s) not understood, their effect unknown (line(s) {first})"


@dataclass(frozen=True)
class PartFootprint:
    """A part's outline in the bed frame, from a plan. ``polygon : (k, 2) float, mm``."""

    name: str
    polygon: np.ndarray


class Verifier:
    def __init__(self, machine: Machine, *, cell_mm: float = 0.5, max_violations: int = 200,
                 max_retract_mm: float = 20.0, max_area_factor: float = 8.0,
                 overhang_deg: float | None = 45.0, strict_overhangs: bool = False, parallel_rows: int = 200_000,
                 bridge_span_mm: float = BRIDGE_MAX_SPAN_MM):
        """overhang_deg : the overhang check's threshold from vertical (None: no overhang check);
        strict_overhangs : unsupported extrusion is a violation (else only reported);
        bridge_span_mm : the overhang check's longest unlabelled bridge over air"""
        if not cell_mm > 0:
            raise UserError(f"cell size must be positive, got {cell_mm}")
        if overhang_deg is not None and not 0 <= overhang_deg < 90:
            raise UserError(f"overhang threshold must be in [0, 90) degrees from vertical, got {overhang_deg}")
        if not bridge_span_mm >= 0:
            raise UserError(f"the longest bridge span must be >= 0 mm, got {bridge_span_mm}")
        self.overhang_deg = overhang_deg
        self.bridge_span_mm = bridge_span_mm
        self.strict_overhangs = strict_overhangs
        self.machine = machine
        self.cell_mm = cell_mm
        self.max_violations = max_violations
        self.max_retract_mm = max_retract_mm
        self.max_area_factor = max_area_factor
        #: files of at least this many rows have their overhang check run in a forked process
        #: (when the machine has two cores) while the collision check runs here
        self.parallel_rows = parallel_rows

    def verify(self, parsed: ParsedGCode, parts: list[PartFootprint] | None = None, *,
               placed: list | None = None, depth_mm: float | None = None) -> Verdict:
        """``parts``: footprints for an FFF program; ``placed``: the placed meshes
        (:func:`hybridfab.gcode.head_collision.load_placed_meshes`) a 5-axis program's head is
        checked against, with the groove ``depth_mm`` (default: the program's header)."""
        verdict = Verdict(moves_checked=int(np.sum(parsed.moves.kind != Kind.OTHER)))
        out: list[Violation] = []
        # a command the parser could not read is one the model left out: the controller may run
        # it (Marlin reads X300.0.1 as X300), so it is a violation, not a silent OK
        for w in parsed.unreadable:
            out.append(Violation(w.line, "unreadable", f"{w.message.removesuffix(' (ignored)')}: "
                                 f"{w.text.strip()[:60]!r}; the controller would not run what was checked"))
        verdict.not_checked = [w.line for w in parsed.not_modelled]
        if parsed.five_axis:
            from hybridfab.gcode import five_axis_check as fc

            out += fc.head_limit_violations(parsed, self.machine, self.max_violations, Violation)
            verdict.notes.append(fc.SCOPE_NOTE)
            if placed:
                hits, note = fc.head_collision_violations(parsed, self.machine, placed, Violation, depth_mm)
                out += hits
                verdict.notes.append(note)
            else:
                verdict.notes.append(fc.NO_PARTS_NOTE)
        else:
            overhangs = None
            if self.overhang_deg is not None:
                ex = self.machine.extrusion
                # a large file's overhang check runs on the other core, beside the collision check
                overhangs = _Background(check_overhangs, parsed, parallel=len(parsed.moves) >= self.parallel_rows,
                                        threshold_deg=self.overhang_deg, filament_mm=ex.filament_diameter_mm,
                                        nozzle_mm=ex.nozzle_diameter_mm, bridge_span_mm=self.bridge_span_mm)
            c0 = time.process_time()
            check_limits(self, parsed, out)
            c1 = time.process_time()
            check_extrusion(self, parsed, out)
            c2 = time.process_time()
            check_collisions(self, parsed, parts, out, verdict)
            c3 = time.process_time()
            verdict.cpu_s.update(limits=c1 - c0, extrusion=c2 - c1, collisions=c3 - c2)
            if overhangs is not None:
                rep, verdict.cpu_s["overhangs"] = overhangs.result()
                verdict.overhangs = rep
                if self.strict_overhangs:
                    for line, length in zip(rep.lines, rep.lengths_mm):
                        out.append(Violation(line, "overhang", f"{length:.2f} mm of extrusion rests on "
                                             f"nothing (steeper than {rep.threshold_deg:g} deg from vertical, "
                                             f"no extrusion or support below)"))
        out.sort(key=lambda v: (v.line, v.kind))
        counts: dict[str, int] = {}
        for v in out:
            counts[v.kind] = counts.get(v.kind, 0) + 1
        verdict.counts = counts
        if len(out) > self.max_violations:
            verdict.truncated = True
        verdict.violations = out[: self.max_violations]
        return verdict


_BACKGROUND: list = []    # what a forked worker of _Background reads (inherited memory, not pickled)


def _run_background() -> tuple:
    fn, args, kw = _BACKGROUND[0]
    c0 = time.process_time()
    out = fn(*args, **kw)
    return out, time.process_time() - c0


class _Background:
    """``fn(*args, **kw)`` in a forked process (the arguments inherited, the answer pickled back),
    or here when ``parallel`` is false, the machine has one core or cannot fork.
    :meth:`result` gives (answer, CPU seconds it took)."""

    def __init__(self, fn, *args, parallel: bool = True, **kw):
        import multiprocessing
        import os

        self._call = (fn, args, kw)
        self._future = self._pool = None
        if parallel and (os.cpu_count() or 1) >= 2 and "fork" in multiprocessing.get_all_start_methods():
            from concurrent.futures import ProcessPoolExecutor

            _BACKGROUND[:] = [self._call]
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork"))
            self._future = self._pool.submit(_run_background)

    def result(self) -> tuple:
        if self._future is None:
            fn, args, kw = self._call
            c0 = time.process_time()
            return fn(*args, **kw), time.process_time() - c0
        try:
            return self._future.result()
        finally:
            self._pool.shutdown()
            _BACKGROUND.clear()


def load_parts(path: str | Path) -> list[PartFootprint]:
    """Footprints from a ``layout.json`` or ``plan.json`` (``parts[].name``, ``parts[].footprint``)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise UserError(f"parts file {str(p)!r} not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{p}: not a JSON file ({exc})") from None
    if isinstance(data, dict) and "layout" in data and "parts" not in data:
        data = data["layout"]
    parts = data.get("parts") if isinstance(data, dict) else None
    if not isinstance(parts, list):
        raise UserError(f"{p}: expected a 'parts' list with 'name' and 'footprint' per part")
    out = []
    for i, part in enumerate(parts):
        try:
            poly = np.asarray(part["footprint"], dtype=float)
            name = str(part.get("label") or part["name"])
        except (KeyError, TypeError, ValueError):
            raise UserError(f"{p}: part {i} has no valid 'name' and 'footprint'") from None
        if poly.ndim != 2 or poly.shape[0] < 3 or poly.shape[1] != 2:
            raise UserError(f"{p}: part {i} footprint must be a list of at least 3 [x, y] points")
        out.append(PartFootprint(name, poly))
    return out


def verify_file(path: str | Path, machine: Machine, *, parts_path: str | Path | None = None,
                **options) -> tuple[Verdict, ParsedGCode]:
    from hybridfab.gcode.parser import parse_file

    parsed = parse_file(path)
    depth_mm = options.pop("depth_mm", None)
    if parsed.five_axis:
        placed = None
        if parts_path and machine.subtractive is not None:
            from hybridfab.gcode.head_collision import load_placed_meshes

            placed = load_placed_meshes(parts_path, machine.subtractive.frame_offset_mm)
        return Verifier(machine, **options).verify(parsed, placed=placed, depth_mm=depth_mm), parsed
    parts = load_parts(parts_path) if parts_path else None
    return Verifier(machine, **options).verify(parsed, parts), parsed
