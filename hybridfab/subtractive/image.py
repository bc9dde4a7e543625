"""Image or SVG -> 2D polylines in the logo's plane, in millimetres.

Raster (PNG/JPG, via OpenCV): gray -> binarise (Otsu or a user threshold) ->
``cv2.findContours`` on the *binary* image (each outline traced once; on a Canny edge map every
1-pixel edge would be traced twice and the carve length would double) -> Douglas-Peucker
simplification with a tolerance in mm -> scaled so that the inked bounding box is
``width_mm`` wide. Two other modes:

``edges``
    the thesis baseline: Canny edge pixels ordered by a greedy nearest-neighbour walk, split
    into polylines wherever the step exceeds 1.5 px (a pen lift). Many more lifts.
``centerline``
    *centre-line (skeleton) mode* for V-bit engraving of thin strokes: the pixel skeleton
    (``skimage.morphology.skeletonize``) traced into polylines. The skeleton breaks into
    branches and spurs; use it for strokes one or two tool widths wide, not filled shapes.

SVG (via svgelements, which applies group transforms and units): every shape's outline,
curves flattened to ``curve_tol_mm``.

Logo frame: u to the right, v up (image rows are flipped), origin at the centre of the inked
bounding box.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError, missing_file

RASTER_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
MODES = ("contours", "edges", "centerline")
#: a step longer than this (pixels) between consecutive edge pixels is a pen lift (edges mode)
EDGE_GAP_PX = 1.5
#: raster outlines are simplified by at least this many pixels (the staircase is not the drawing)
STAIRCASE_PX = 0.7


@dataclass(frozen=True)
class Paths2D:
    """Polylines in the logo plane.

    polylines : list of (k, 2) float, mm -- closed ones repeat their first point at the end
    closed : list of bool
    mode : str -- "contours", "edges", "centerline" or "svg"
    mm_per_unit : float -- scale from pixels / SVG user units to mm
    """

    polylines: list
    closed: list
    mode: str
    mm_per_unit: float
    source: str = ""
    notes: list = field(default_factory=list)

    @property
    def size_mm(self) -> tuple[float, float]:
        pts = np.vstack(self.polylines)
        ext = pts.max(axis=0) - pts.min(axis=0)
        return float(ext[0]), float(ext[1])

    @property
    def n_points(self) -> int:
        return int(sum(len(p) for p in self.polylines))

    @property
    def length_mm(self) -> float:
        return float(sum(polyline_length(p) for p in self.polylines))


def polyline_length(p: np.ndarray) -> float:
    """Length of a polyline ``p : (k, d)``."""
    p = np.asarray(p, float)
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0


# -- raster ---------------------------------------------------------------------------------------
def read_gray(path: str | Path) -> np.ndarray:
    """Read a raster image as (h, w) uint8 gray; transparent pixels count as white paper."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise missing_file(p, "image")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise UserError(f"{p}: cannot read the image (not a PNG/JPG/BMP/TIFF file, or corrupt)")
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    if img.ndim == 2:
        return img
    if img.shape[2] == 4:
        alpha = img[:, :, 3:4].astype(float) / 255.0
        rgb = img[:, :, :3].astype(float) * alpha + 255.0 * (1 - alpha)
        img = rgb.astype(np.uint8)
    return cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2GRAY)


def binarize(gray: np.ndarray, threshold: float | None = None, invert: bool = False) -> np.ndarray:
    """Ink mask (h, w) uint8 in {0, 255}: pixels darker than ``threshold`` (Otsu when None);
    ``invert`` for light ink on a dark background."""
    import cv2

    gray = np.asarray(gray, dtype=np.uint8)
    if threshold is None:
        _, ink = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    else:
        if not 0 < threshold <= 255:
            raise UserError(f"threshold must be in (0, 255], got {threshold}")
        ink = np.where(gray < threshold, 255, 0).astype(np.uint8)
    if invert:
        ink = 255 - ink
    n_ink = int(np.count_nonzero(ink))
    if n_ink == 0 or n_ink == ink.size:
        raise UserError("the image has nothing to carve (it is one uniform colour after "
                        "thresholding); give a --threshold or another image")
    return ink


def contour_polylines(ink: np.ndarray) -> tuple[list, list]:
    """Outlines of the ink (outer boundaries and holes, each once), in pixel coordinates
    (x = column, y = row). Returns (polylines (k, 2) closed, closed flags)."""
    import cv2

    contours, _ = cv2.findContours(ink, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    polys, closed = [], []
    for c in contours:
        c = c.reshape(-1, 2).astype(float)
        if len(c) < 2:
            continue  # an isolated pixel has no outline to follow
        polys.append(np.vstack([c, c[:1]]))
        closed.append(True)
    return polys, closed


def greedy_order(points: np.ndarray, start: int = 0) -> np.ndarray:
    """Nearest-neighbour walk over ``points : (n, d)`` (the thesis' greedy TSP); a KD-tree with
    a growing neighbour count, not an O(n^2) scan."""
    from scipy.spatial import cKDTree

    n = len(points)
    tree = cKDTree(points)
    visited = np.zeros(n, bool)
    order = np.empty(n, np.int64)
    cur = start
    for i in range(n):
        order[i] = cur
        visited[cur] = True
        if i == n - 1:
            break
        k = 8
        while True:
            kk = min(k, n)
            _, idx = tree.query(points[cur], k=kk)
            idx = np.atleast_1d(idx)
            free = idx[~visited[idx]]
            if free.size:
                cur = int(free[0])
                break
            if kk == n:
                raise AssertionError("greedy walk lost an unvisited point")
            k *= 4
    return order


def split_at_gaps(points: np.ndarray, gap: float) -> list:
    """Split an ordered point list into polylines wherever a step exceeds ``gap``."""
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cuts = np.flatnonzero(step > gap) + 1
    return [seg for seg in np.split(points, cuts) if len(seg) >= 2]


def edge_polylines(gray: np.ndarray) -> tuple[list, list]:
    """The thesis baseline: Canny edge pixels ordered greedily, split at pen lifts."""
    import cv2

    edges = cv2.Canny(cv2.GaussianBlur(gray, (3, 3), 0), 50, 150)
    rows, cols = np.nonzero(edges)
    if rows.size < 2:
        raise UserError("the image has nothing to carve (no edges found)")
    pts = np.c_[cols, rows].astype(float)
    pts = pts[greedy_order(pts)]
    polys = split_at_gaps(pts, EDGE_GAP_PX)
    return polys, [False] * len(polys)


def centerline_polylines(ink: np.ndarray) -> tuple[list, list]:
    """Centre lines of the strokes: the skeleton traced into polylines (pixel coordinates)."""
    from skimage.morphology import skeletonize

    skel = skeletonize(ink > 0)
    rows, cols = np.nonzero(skel)
    pix = {(int(r), int(c)) for r, c in zip(rows, cols)}
    if len(pix) < 2:
        raise UserError("the image has nothing to carve in centre-line mode (the skeleton is empty)")
    ortho = ((0, 1), (1, 0), (0, -1), (-1, 0))
    diag = ((1, 1), (1, -1), (-1, 1), (-1, -1))

    def neighbours(p):
        r, c = p
        out = [(r + dr, c + dc) for dr, dc in ortho if (r + dr, c + dc) in pix]
        for dr, dc in diag:
            q = (r + dr, c + dc)
            # a diagonal step is redundant when an orthogonal neighbour links the same pixels
            if q in pix and (r + dr, c) not in pix and (r, c + dc) not in pix:
                out.append(q)
        return out

    adj = {p: neighbours(p) for p in pix}
    used: set = set()
    polys = []
    starts = sorted(pix, key=lambda p: (len(adj[p]) == 2, p))  # ends and junctions first
    for s in starts:
        for q0 in adj[s]:
            if frozenset((s, q0)) in used:
                continue
            line = [s]
            p, q = s, q0
            while True:
                used.add(frozenset((p, q)))
                line.append(q)
                nxt = [w for w in adj[q] if frozenset((q, w)) not in used]
                if len(adj[q]) != 2 or not nxt:
                    break
                p, q = q, nxt[0]
            polys.append(np.array([(c, r) for r, c in line], float))
    return polys, [bool(np.all(pl[0] == pl[-1])) for pl in polys]


# -- SVG ------------------------------------------------------------------------------------------
def svg_polylines(path: str | Path, samples_across: int = 4000) -> tuple[list, list]:
    """Outlines of every shape in an SVG (transforms applied), curves sampled densely (a step of
    1/``samples_across`` of the drawing's size, at least 16 points per curve); the caller
    simplifies them to a tolerance in mm once the scale is known. Coordinates: y up."""
    import svgelements as se

    p = Path(path)
    if not p.is_file():
        raise UserError(f"SVG file {str(p)!r} not found")
    try:
        svg = se.SVG.parse(str(p))
    except Exception as exc:
        raise UserError(f"{p}: cannot read the SVG ({str(exc).splitlines()[0][:100] if str(exc) else type(exc).__name__})") from None
    box = svg.bbox()
    if box is None:
        raise UserError(f"{p}: the SVG has nothing to carve (no paths or shapes)")
    step = max(box[2] - box[0], box[3] - box[1], 1e-9) / samples_across
    polys, closed = [], []
    for el in svg.elements():
        if not isinstance(el, se.Shape):
            continue
        try:
            path_el = abs(se.Path(el))
        except Exception:
            continue
        for sub in path_el.as_subpaths():
            sub = se.Path(sub)
            pts: list = []
            is_closed = False
            for seg in sub:
                if isinstance(seg, se.Move):
                    if seg.end is not None:
                        pts.append((seg.end.x, seg.end.y))
                    continue
                if seg.start is None or seg.end is None:
                    continue
                if isinstance(seg, se.Close):
                    is_closed = True
                if isinstance(seg, (se.Line, se.Close)):
                    pts.append((seg.end.x, seg.end.y))
                    continue
                n = max(16, int(np.ceil(seg.length(error=1e-4) / step)))
                t = np.linspace(0, 1, n + 1)[1:]
                xy = np.asarray(seg.npoint(t), float)
                pts.extend(map(tuple, xy))
            arr = np.asarray(pts, float)
            if len(arr) >= 2:
                arr = arr * np.array([1.0, -1.0])  # SVG y points down
                is_closed = is_closed or bool(np.allclose(arr[0], arr[-1]))
                if is_closed and not np.allclose(arr[0], arr[-1]):
                    arr = np.vstack([arr, arr[:1]])
                polys.append(arr)
                closed.append(is_closed)
    if not polys:
        raise UserError(f"{p}: the SVG has nothing to carve (no paths or shapes)")
    return polys, closed


# -- scaling and simplification -------------------------------------------------------------------
def simplify(poly: np.ndarray, tol: float) -> np.ndarray:
    """Douglas-Peucker simplification (shapely) keeping the end points; ``tol`` in the units of
    ``poly``."""
    from shapely.geometry import LineString

    if tol <= 0 or len(poly) <= 2:
        return poly
    out = np.asarray(LineString(poly).simplify(tol, preserve_topology=False).coords, float)
    return out if len(out) >= 2 else poly[[0, -1]]


def scale_to_width(polys: list, closed: list, width_mm: float, simplify_mm: float, *, flip_y: bool,
                   mode: str, source: str = "", min_tol_units: float = 0.0) -> Paths2D:
    """Scale polylines so that their bounding box is ``width_mm`` wide, centre it, simplify
    (tolerance ``simplify_mm``, at least ``min_tol_units`` in input units)."""
    if not (np.isfinite(width_mm) and width_mm > 0):
        raise UserError(f"the logo width must be a positive number of mm, got {width_mm}")
    if not polys:
        raise UserError(f"{source or 'the input'}: nothing to carve")
    pts = np.vstack(polys)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    w = float(hi[0] - lo[0])
    if w <= 0:
        raise UserError(f"{source or 'the input'}: the inked area has zero width; nothing to scale")
    s = width_mm / w
    simplify_mm = max(simplify_mm, min_tol_units * s)
    centre = (lo + hi) / 2
    sign = np.array([1.0, -1.0 if flip_y else 1.0])
    out, out_closed = [], []
    for poly, c in zip(polys, closed):
        q = (np.asarray(poly, float) - centre) * s * sign
        q = simplify(q, simplify_mm)
        if polyline_length(q) <= 1e-9:
            continue
        out.append(q)
        out_closed.append(c)
    if not out:
        raise UserError(f"{source or 'the input'}: nothing to carve after simplification")
    return Paths2D(out, out_closed, mode, s, source)


def raster_paths(gray: np.ndarray, width_mm: float, *, mode: str = "contours",
                 threshold: float | None = None, invert: bool = False, simplify_mm: float = 0.05,
                 source: str = "") -> Paths2D:
    """A gray image (h, w) uint8 -> :class:`Paths2D` of ``width_mm`` (inked bounding box)."""
    if mode not in MODES:
        raise UserError(f"unknown path mode {mode!r}; choose one of {', '.join(MODES)}")
    if mode == "edges":
        binarize(gray, threshold, invert)  # same "nothing to carve" check as the other modes
        polys, closed = edge_polylines(gray)
    else:
        ink = binarize(gray, threshold, invert)
        polys, closed = contour_polylines(ink) if mode == "contours" else centerline_polylines(ink)
    if not polys:
        raise UserError(f"{source or 'the image'}: nothing to carve (no outline longer than a pixel)")
    # a tolerance below ~0.7 px would keep the pixel staircase (+4.5 % length on a circle)
    out = scale_to_width(polys, closed, width_mm, simplify_mm, flip_y=True, mode=mode, source=source,
                         min_tol_units=STAIRCASE_PX if simplify_mm > 0 else 0.0)
    if mode == "centerline":
        out.notes.append("centre-line (skeleton) mode: strokes followed along their pixel skeleton")
    if mode == "edges":
        out.notes.append("edges mode (thesis baseline): Canny pixels ordered greedily")
    return out


def load_paths(path: str | Path, width_mm: float, *, mode: str = "contours",
               threshold: float | None = None, invert: bool = False, simplify_mm: float = 0.05
               ) -> Paths2D:
    """A raster image or SVG file -> :class:`Paths2D` of ``width_mm``."""
    p = Path(path)
    if not (np.isfinite(width_mm) and width_mm > 0):
        raise UserError(f"the logo width must be a positive number of mm, got {width_mm}")
    suffix = p.suffix.lower()
    if suffix == ".svg":
        polys, closed = svg_polylines(p)
        return scale_to_width(polys, closed, width_mm, simplify_mm, flip_y=False, mode="svg",
                              source=str(p))
    if suffix not in RASTER_SUFFIXES:
        raise UserError(f"{p}: unsupported image format {p.suffix!r}; use PNG, JPG or SVG")
    return raster_paths(read_gray(p), width_mm, mode=mode, threshold=threshold, invert=invert,
                        simplify_mm=simplify_mm, source=str(p))
