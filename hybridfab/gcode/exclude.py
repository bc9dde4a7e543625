"""Cancel objects the way a cancel-object tool does, and check that the rest stays valid.

:func:`exclude_objects` removes the labelled blocks of some parts from a G-code text the way
firmware cancels them (Marlin's ``M486 P``, Klipper's ``EXCLUDE_OBJECT NAME=``, OctoPrint's
Cancel Objects): the moves inside the cancelled labels do not run, every other command there
does (temperatures, fan, modes, ``G92``), and the E axis goes on from where the skipped moves
would have left it (a ``G92 E`` after each skipped block in absolute E: firmware keeps counting
E through a skipped object). Labels are read from PrusaSlicer's ``; printing object NAME`` /
``; stop printing object NAME`` comments, which every flavour of our writer and PrusaSlicer write.

:func:`check_exclusions` cancels every set of up to ``max_parts`` parts of a plan and runs the
independent verifier (:class:`hybridfab.gcode.verify.Verifier`) on what remains: a block that
is not self-contained (a travel into a part outside its label, an unbalanced retract, a
descent that relies on the lift of a part that may be cancelled) fails it.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass

from hybridfab.gcode.writer import fmt

_BEGIN = re.compile(r"^;\s*printing object\s+(.+?)\s*$")
_END = re.compile(r"^;\s*stop printing object\s+(.+?)\s*$")
_MOTION = re.compile(r"^(G0|G1|G2|G3|G5|G10|G11)(?![0-9])", re.I)
_E_WORD = re.compile(r"\bE(-?[0-9.]+)", re.I)
_F_WORD = re.compile(r"\bF([0-9.]+)", re.I)


def object_labels(text: str) -> list[str]:
    """The object labels of a file, in order of first appearance."""
    out: list[str] = []
    for line in text.splitlines():
        m = _BEGIN.match(line.strip())
        if m and m.group(1) not in out:
            out.append(m.group(1))
    return out


def exclude_objects(text: str, labels) -> str:
    """``text`` with the objects whose label is in ``labels`` cancelled (see the module doc)."""
    cancel = set(labels)
    unknown = cancel - set(object_labels(text))
    if unknown:
        raise ValueError(f"no object labelled {sorted(unknown)} in the file")
    out: list[str] = []
    relative_e = False
    skipping = False
    e_abs = 0.0          # the absolute E register as the file's own moves set it
    dropped_e = dropped_f = None
    for line in text.splitlines():
        s = line.strip()
        code = s.split(";", 1)[0].strip()
        up = code.upper()
        m = _BEGIN.match(s)
        if m:
            skipping = m.group(1) in cancel
            dropped_e = dropped_f = None
        if up.startswith("M82"):
            relative_e = False
        elif up.startswith("M83"):
            relative_e = True
        elif up.startswith("G92"):
            e = _E_WORD.search(code)
            if e:
                e_abs = float(e.group(1))
        if code and _MOTION.match(up):
            e = _E_WORD.search(code)
            if e and not relative_e:
                e_abs = float(e.group(1))
            if skipping:
                if e is not None:
                    dropped_e = e_abs
                f = _F_WORD.search(code)
                if f:
                    dropped_f = f.group(1)
                continue
        if _END.match(s) and skipping:
            out.append(line)
            if dropped_e is not None and not relative_e:
                out.append(f"G92 E{fmt(dropped_e, 5)} ; E after the cancelled object's moves")
            if dropped_f is not None:
                out.append(f"G1 F{dropped_f} ; feed rate after the cancelled object's moves")
            skipping = False
            continue
        out.append(line)
    return "\n".join(out) + "\n"


@dataclass
class ExclusionCheck:
    cancelled: tuple[str, ...]
    verdict: object          # hybridfab.gcode.verify.Verdict

    @property
    def ok(self) -> bool:
        return self.verdict.ok


def check_exclusions(text: str, machine, parts=None, *, max_parts: int = 2, cell_mm: float = 0.5,
                     labels=None) -> list[ExclusionCheck]:
    """Verify ``text`` with every set of 1..``max_parts`` objects cancelled.

    parts : :class:`hybridfab.gcode.verify.PartFootprint` of the plate (the cancelled ones are
        left out of each check), or None
    labels : the labels to cancel (default: every object of the file)
    """
    from hybridfab.gcode.parser import parse_gcode
    from hybridfab.gcode.verify import Verifier

    labels = object_labels(text) if labels is None else list(labels)
    verifier = Verifier(machine, cell_mm=cell_mm)
    out = []
    for k in range(1, max_parts + 1):
        for subset in itertools.combinations(labels, k):
            rest = exclude_objects(text, subset)
            keep = None if parts is None else [p for p in parts if not any(_same(p.name, c) for c in subset)]
            out.append(ExclusionCheck(subset, verifier.verify(parse_gcode(rest), keep)))
    return out


def _same(name: str, label: str) -> bool:
    """A part name matches its label (``NAME`` or ``NAME id:N copy M``)."""
    return label == name or label.startswith(f"{name} id:")


__all__ = ["ExclusionCheck", "check_exclusions", "exclude_objects", "object_labels"]
