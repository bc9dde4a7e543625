"""Text to carve (serial numbers, names): a string -> :class:`Paths2D` polylines in the logo plane.

``font = "single"`` (default) draws each stroke of a single-stroke Hershey font (the
``Hershey-Fonts`` package, Roman simplex "futural"): every stroke is one open groove, a letter
has no outline. ``font = "outline"`` uses the outline of DejaVu Sans (matplotlib's
``TextPath``): each glyph's contours are carved as closed polylines.

``height_mm`` is the cap height: a capital H is that tall (ascenders reach about as high,
descenders go below). The text's frame is the logo frame of :mod:`.image`: u to the right, v
up, origin at the centre of the inked box.

Placeholders in the text: ``{copy}`` (the placed copy, 1, 2...; format specs work, as in
``{copy:03d}``), ``{part}`` (the part's name) and ``{date}`` (the day, YYYY-MM-DD).
"""

from __future__ import annotations

import datetime
import difflib

import numpy as np

from hybridfab.errors import UserError
from hybridfab.subtractive.image import Paths2D, polyline_length, simplify

FONTS = ("single", "outline")
HERSHEY_FONT = "futural"
OUTLINE_FAMILY = "DejaVu Sans"


def expand_text(template: str, *, copy: int = 1, part: str = "", date: str | None = None) -> str:
    """``template`` with ``{copy}``, ``{part}`` and ``{date}`` filled in (format specs allowed);
    an unknown placeholder or a bad spec is a UserError naming it."""
    from hybridfab.config.carve import check_text

    check_text(template)
    values = {"copy": int(copy), "part": part, "date": date or datetime.date.today().isoformat()}
    try:
        return template.format(**values)
    except (ValueError, TypeError) as exc:
        raise UserError(f"text {template!r}: {exc}") from None


def _single_stroke(text: str) -> tuple[list, float]:
    """(strokes in font units with v up, the cap height in font units)."""
    from HersheyFonts import HersheyFonts

    font = HersheyFonts()
    font.load_default_font(HERSHEY_FONT)
    missing = sorted({c for c in text if c not in font.all_glyphs and c not in "\n"})
    if missing:
        raise UserError(f"text {text!r}: the single-stroke font has no {', '.join(repr(c) for c in missing)} "
                        f"(it draws printable ASCII); use font = \"outline\" or other characters")
    # the font's y axis points down (a 'g' descends to larger y)
    strokes = [np.array(s, float) * (1.0, -1.0) for s in font.strokes_for_text(text) if len(s) >= 2]
    cap = np.vstack([np.array(s, float) for s in font.strokes_for_text("H")])
    return strokes, float(cap[:, 1].max() - cap[:, 1].min())


def _outline(text: str) -> tuple[list, float]:
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextPath

    prop = FontProperties(family=OUTLINE_FAMILY)
    polys = [np.asarray(p, float) for p in TextPath((0, 0), text, size=100, prop=prop).to_polygons()]
    cap = TextPath((0, 0), "H", size=100, prop=prop).get_extents()
    closed = []
    for p in polys:
        if len(p) >= 3 and not np.allclose(p[0], p[-1]):
            p = np.vstack([p, p[:1]])
        closed.append(p)
    return [p for p in closed if len(p) >= 3], float(cap.height)


def text_paths(text: str, height_mm: float, *, font: str = "single", simplify_mm: float = 0.02) -> Paths2D:
    """The polylines of ``text`` with capitals ``height_mm`` tall (module docstring)."""
    if font not in FONTS:
        close = difflib.get_close_matches(str(font), FONTS, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise UserError(f"unknown font {font!r}; {hint}choose one of {', '.join(FONTS)}")
    if not (np.isfinite(height_mm) and height_mm > 0):
        raise UserError(f"height_mm must be a positive number, got {height_mm}")
    if not text.strip():
        raise UserError("the text is empty: nothing to carve")
    polys, cap = _single_stroke(text) if font == "single" else _outline(text)
    if not polys:
        raise UserError(f"text {text!r}: the {font} font draws nothing for it (characters it does not have?)")
    pts = np.vstack(polys)
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    scale = height_mm / cap
    tol = min(simplify_mm, height_mm / 200)    # fine detail kept on small serial numbers
    out_polys, closed = [], []
    for poly in polys:
        q = simplify((poly - centre) * scale, tol)
        if polyline_length(q) > 1e-9:
            out_polys.append(q)
            closed.append(font == "outline")
    out = Paths2D(out_polys, closed, f"text-{font}", scale, f"text {text!r}")
    out.notes.append(f"text {text!r}, {font} font ({HERSHEY_FONT if font == 'single' else OUTLINE_FAMILY}), "
                     f"cap height {height_mm:g} mm")
    return out
