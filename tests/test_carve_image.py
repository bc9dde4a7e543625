"""Image/SVG -> 2D paths, and their ordering through the TSP stage."""

import math

import cv2
import numpy as np
import pytest

from hybridfab.errors import UserError
from hybridfab.subtractive.image import load_paths, polyline_length, raster_paths
from hybridfab.subtractive.ordering import (
    nearest_neighbour,
    order_paths,
    order_problem,
    penup_length,
)


def _rings_image():
    """Filled disc (r 80 px) with a hole (r 40 px) and a filled square (60 px): 3 outlines."""
    img = np.full((300, 500), 255, np.uint8)
    cv2.circle(img, (120, 150), 80, 0, -1)
    cv2.circle(img, (120, 150), 40, 255, -1)
    cv2.rectangle(img, (300, 100), (360, 160), 0, -1)
    return img


def test_contours_are_not_doubled():
    img = _rings_image()
    # the ink's bounding box spans x = 40 .. 360 px (pixel centres): 320 px -> 64 mm, 0.2 mm/px
    paths = raster_paths(img, 64.0)
    assert len(paths.polylines) == 3 and all(paths.closed)
    s = paths.mm_per_unit
    assert s == pytest.approx(64.0 / 320.0)
    # outlines through the boundary pixel centres: circles r - 0.5 px, the square 60 px a side
    expected_px = 2 * math.pi * (80 - 0.5) + 2 * math.pi * (40 + 0.5) + 4 * 60
    assert paths.length_mm == pytest.approx(expected_px * s, rel=0.02)
    assert paths.size_mm[0] == pytest.approx(64.0)


def test_canny_contours_would_double_the_length():
    """The pitfall the binary route avoids: findContours on an edge map traces edges twice."""
    img = _rings_image()
    edges = cv2.Canny(img, 50, 150)
    contours, _ = cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    doubled = sum(cv2.arcLength(c, True) for c in contours)
    ours = raster_paths(img, 64.0, simplify_mm=0.0).length_mm / (64.0 / 320.0)
    assert doubled > 1.6 * ours


def test_simplification_keeps_the_shape():
    img = _rings_image()
    fine = raster_paths(img, 64.0, simplify_mm=0.0)   # raw pixel staircase
    coarse = raster_paths(img, 64.0, simplify_mm=0.05)
    assert coarse.n_points < fine.n_points / 3
    # the staircase is ~4.5 % longer than the outline; simplification removes that excess
    assert fine.length_mm > coarse.length_mm > fine.length_mm / 1.06


def test_edges_baseline_and_centerline_modes():
    img = _rings_image()
    edges = raster_paths(img, 64.0, mode="edges")
    contours = raster_paths(img, 64.0)
    assert edges.mode == "edges" and "baseline" in edges.notes[0]
    assert len(edges.polylines) >= len(contours.polylines)
    stroke = np.full((200, 300), 255, np.uint8)
    cv2.line(stroke, (20, 100), (280, 100), 0, 9)
    centre = raster_paths(stroke, 52.0, mode="centerline")
    assert "centre-line" in centre.notes[0]
    # one straight stroke: the skeleton is one line about as long as the stroke
    longest = max(polyline_length(p) for p in centre.polylines)
    assert longest == pytest.approx(52.0, rel=0.1)


def test_svg_applies_group_transforms(tmp_path):
    svg = tmp_path / "t.svg"
    svg.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="100" height="100" viewBox="0 0 100 100">'
                   '<g transform="translate(0 100) scale(1 -1)">'
                   '<path d="M 10 10 L 90 10" stroke="black"/>'       # y = 10 up from the bottom
                   '<circle cx="50" cy="70" r="10" fill="none" stroke="black"/></g></svg>')
    paths = load_paths(svg, 80.0, simplify_mm=0.001)
    assert paths.size_mm[0] == pytest.approx(80.0)
    line = next(p for p, c in zip(paths.polylines, paths.closed) if not c)
    circle = next(p for p, c in zip(paths.polylines, paths.closed) if c)
    # not mirrored: the circle lies above the line (y up), as drawn after the flip
    assert circle[:, 1].mean() > line[:, 1].mean() + 50
    assert polyline_length(circle) == pytest.approx(2 * math.pi * 10, rel=1e-3)


def test_order_not_worse_than_nearest_neighbour():
    rng = np.random.default_rng(3)
    img = np.full((400, 400), 255, np.uint8)
    for x, y in rng.integers(20, 380, size=(25, 2)):
        cv2.circle(img, (int(x), int(y)), 6, 0, -1)
    paths = raster_paths(img, 80.0)
    problem = order_problem(paths)
    nn = problem.objective(nearest_neighbour(problem))
    ordered = order_paths(paths)
    assert ordered.penup_mm <= nn + 1e-9
    assert ordered.penup_mm == pytest.approx(penup_length(ordered.polylines))
    assert ordered.lifts == len(paths.polylines) - 1
    assert ordered.carve_mm == pytest.approx(paths.length_mm)
    # every polyline is carved exactly once (as a set of point multisets)
    assert sorted(len(p) for p in ordered.polylines) == sorted(len(p) for p in paths.polylines)


def test_nearest_neighbour_is_valid():
    img = _rings_image()
    problem = order_problem(raster_paths(img, 64.0))
    assert problem.violations(nearest_neighbour(problem)) == []


@pytest.mark.parametrize("case", ["missing", "garbage", "blank", "black", "zero_width", "bad_suffix",
                                  "bad_svg", "empty_svg"])
def test_bad_inputs_are_one_line_errors(tmp_path, case):
    p = tmp_path / "img.png"
    width = 30.0
    if case == "missing":
        p = tmp_path / "nope.png"
    elif case == "garbage":
        p.write_bytes(b"not a png at all")
    elif case == "blank":
        cv2.imwrite(str(p), np.full((50, 50), 255, np.uint8))
    elif case == "black":
        cv2.imwrite(str(p), np.zeros((50, 50), np.uint8))
    elif case == "zero_width":
        img = np.full((50, 50), 255, np.uint8)
        img[10:40, 20:25] = 0
        cv2.imwrite(str(p), img)
        width = 0.0
    elif case == "bad_suffix":
        p = tmp_path / "img.gif"
        p.write_bytes(b"GIF89a")
    elif case == "bad_svg":
        p = tmp_path / "x.svg"
        p.write_text("<svg><path d='M 0 0 L")
    elif case == "empty_svg":
        p = tmp_path / "x.svg"
        p.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"></svg>')
    with pytest.raises(UserError) as exc:
        load_paths(p, width)
    assert "\n" not in str(exc.value) and str(exc.value)


def test_a_vertical_line_has_zero_width():
    img = np.full((50, 50), 255, np.uint8)
    img[5:45, 25] = 0
    with pytest.raises(UserError, match="zero width"):
        raster_paths(img, 10.0)
