"""The subtractive head's bodies against the printed parts, for every move of a 5-axis program.

The head is three solids stacked along the tool axis from the tip, in the head frame after the
B/C rotations (``[subtractive.bodies]`` of the profile, :class:`hybridfab.machine.HeadBodies`):
the tool (a cylinder), the holder (a cylinder) and the spindle (a box centred on the axis). A
head-frame point ``h`` (tip at the origin, +z up the tool axis) is at ``q + R (d + h)`` in the
machine frame, with ``q`` the X/Y/Z joints, ``R = Rz(theta_z) Ry(theta_y)`` and ``d`` the
tool-tip offset, as in :mod:`hybridfab.kinematics`.

What is checked, and how exactly:

* The moves are interpolated in joint space, as a controller does, and sampled so that no
  point of any body moves more than ``sweep_mm`` between two samples (the bound uses the
  farthest body point's lever arm about the rotary axes: ``|dq| + r_max (|dB| + |dC|)``).
* Each part (its mesh at its placed 4 x 4 pose) is sampled on its surface so that every
  surface point is within ``rho = spacing_mm * sqrt(5) / 2`` of a sample
  (:func:`surface_samples`).
* Each body is grown by its margin ``rho + sweep / 2``, where ``sweep`` is ``sweep_mm`` scaled
  by the body's own lever arm over the farthest one (the tool moves less than the spindle's
  corners when the head turns), and tested against the surface samples (cKDTree). A body that touches a surface anywhere between two samples of
  a move therefore has a surface sample inside its grown shape at one of them: the check may
  report a contact up to the margin too early, never miss one.
* Only the tool's cutting end may touch the part being carved (the part nearest to the tip):
  the tool from its tip up to ``depth + axial_tol_mm`` along the axis. The shank above it must
  stay clear of that part, and the whole tool, the holder and the spindle clear of every part.

A contact is reported once per (line, body, part).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError

#: default surface sampling (mm) and swept distance between two samples of a move (mm)
SPACING_MM = 0.5
SWEEP_MM = 0.5
#: how far above the groove depth the cutting end reaches along the axis (the tool axis may be
#: a few degrees off the surface normal inside pole ramps, lifting one side of the tool's end)
AXIAL_TOL_MM = 0.2


@dataclass(frozen=True)
class Body:
    """One solid of the head in the head frame: along the axis from ``z0`` to ``z1`` (mm above
    the tip); a cylinder of ``radius`` (``kind`` "cylinder") or a box of half widths
    ``half_x``, ``half_y`` along the head frame's x and y (``kind`` "box")."""

    name: str
    kind: str
    z0: float
    z1: float
    radius: float = 0.0
    half_x: float = 0.0
    half_y: float = 0.0

    @property
    def half_width(self) -> float:
        return self.radius if self.kind == "cylinder" else math.hypot(self.half_x, self.half_y)


def head_bodies(bodies) -> list[Body]:
    """tool, holder, spindle from a :class:`hybridfab.machine.HeadBodies`."""
    z_tool = bodies.tool_length_mm
    z_holder = z_tool + bodies.holder_length_mm
    return [Body("tool", "cylinder", 0.0, z_tool, radius=bodies.tool_diameter_mm / 2),
            Body("holder", "cylinder", z_tool, z_holder, radius=bodies.holder_diameter_mm / 2),
            Body("spindle", "box", z_holder, z_holder + bodies.spindle_z_mm,
                 half_x=bodies.spindle_x_mm / 2, half_y=bodies.spindle_y_mm / 2)]


def body_corners(body: Body) -> np.ndarray:
    """Head-frame points that bound the body: the box's 8 corners, or the cylinder's two end
    circles sampled at 16 points each."""
    if body.kind == "box":
        sx, sy = body.half_x, body.half_y
        return np.array([(x, y, z) for x in (-sx, sx) for y in (-sy, sy) for z in (body.z0, body.z1)])
    t = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.c_[body.radius * np.cos(t), body.radius * np.sin(t)]
    return np.r_[np.c_[ring, np.full(16, body.z0)], np.c_[ring, np.full(16, body.z1)]]


def head_frames(joints, offset_mm) -> tuple[np.ndarray, np.ndarray]:
    """(tip (n, 3), R (n, 3, 3)) of joints (n, 5) (X, Y, Z mm, theta_z, theta_y rad): a head-frame
    point h is at ``tip + R h``."""
    from hybridfab.kinematics import rotation

    q = np.atleast_2d(np.asarray(joints, float))
    R = rotation(q[:, 3], q[:, 4])
    return q[:, :3] + R @ np.asarray(offset_mm, float), R


def body_points_world(joints, offset_mm, body: Body, head_points=None) -> np.ndarray:
    """(n, k, 3) machine-frame positions of head-frame points of ``body`` (default its
    :func:`body_corners`) at each of the joints (n, 5)."""
    h = body_corners(body) if head_points is None else np.asarray(head_points, float)
    tip, R = head_frames(joints, offset_mm)
    return tip[:, None, :] + np.einsum("nij,kj->nki", R, h)


# -- the parts ---------------------------------------------------------------------------------


@dataclass
class PlacedMesh:
    """A printed part in the machine frame, with its surface samples and their cKDTree."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    points: np.ndarray
    tree: object


def covering_radius(spacing_mm: float) -> float:
    """How far a surface point may be from the nearest of :func:`surface_samples`."""
    return spacing_mm * math.sqrt(5) / 2


def surface_samples(vertices: np.ndarray, faces: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Points on the triangles such that every surface point is within
    :func:`covering_radius` (``spacing_mm * sqrt(5) / 2``) of one.

    Each triangle is cut by lines parallel to its longest edge, at most ``spacing_mm`` apart
    from that edge to the opposite corner, and each chord is sampled at most ``spacing_mm``
    apart, its ends included. Seen from the longest edge the triangle only narrows towards the
    corner, so a point's foot on the chord below it lies on that chord: the point is within
    ``sqrt(s^2 + (s/2)^2)`` of a sample. About one sample per ``spacing_mm^2`` of area, slivers
    included.
    """
    tri = np.asarray(vertices, float)[np.asarray(faces, np.int64)]
    e = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)          # edge k: corner k -> k+1
    k = np.argmax(e, axis=1)
    order = (np.arange(3)[None, :] + k[:, None]) % 3
    t = np.take_along_axis(tri, order[:, :, None], axis=1)       # longest edge: corner 0 -> 1
    base = t[:, 1] - t[:, 0]
    length = np.linalg.norm(base, axis=1)
    ok = length > 0
    t, base, length = t[ok], base[ok], length[ok]
    u = base / length[:, None]
    rel = t[:, 2] - t[:, 0]
    foot = np.sum(rel * u, axis=1)
    up = rel - foot[:, None] * u
    height = np.linalg.norm(up, axis=1)
    rows = np.maximum(np.ceil(height / spacing_mm).astype(np.int64), 1)
    # one entry per chord: its triangle and its height fraction y in [0, 1]
    tri_of_row = np.repeat(np.arange(len(t)), rows + 1)
    first = np.repeat(np.cumsum(rows + 1) - (rows + 1), rows + 1)
    y = (np.arange(len(tri_of_row)) - first) / np.repeat(rows, rows + 1)
    chord = length[tri_of_row] * (1 - y)
    n = np.ceil(chord / spacing_mm).astype(np.int64) + 1
    n[chord <= 0] = 1
    row_of_pt = np.repeat(np.arange(len(y)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    i = np.arange(len(row_of_pt)) - start
    f = np.where(np.repeat(n, n) > 1, i / np.maximum(np.repeat(n, n) - 1, 1), 0.0)
    tr = tri_of_row[row_of_pt]
    yy = y[row_of_pt]
    x = foot[tr] * yy + f * chord[row_of_pt]
    return t[tr, 0] + x[:, None] * u[tr] + yy[:, None] * up[tr]


def placed_mesh(name: str, vertices, faces, spacing_mm: float = SPACING_MM) -> PlacedMesh:
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    pts = surface_samples(v, f, spacing_mm)
    return PlacedMesh(name, v, f, pts, cKDTree(pts))


def load_placed_meshes(path: str | Path, frame_offset_mm=(0.0, 0.0, 0.0),
                       spacing_mm: float = SPACING_MM) -> list[PlacedMesh]:
    """Every placed copy of a ``layout.json`` / ``plan.json`` (``parts[]`` or ``layout.parts[]``
    with ``name``, ``copy``, ``mesh`` and the 4 x 4 ``transform``, mesh file -> bed), moved into
    the subtractive machine frame (``+ frame_offset_mm``). Names are ``name#copy``."""
    from hybridfab.mesh import load_mesh

    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"parts file {str(p)!r} not found; give the layout.json or plan.json") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{p}: not a JSON file ({str(exc).splitlines()[0][:80]})") from None
    entries = None
    for cand in (data.get("parts") if isinstance(data, dict) else None,
                 (data.get("layout") or {}).get("parts") if isinstance(data, dict) else None):
        if isinstance(cand, list) and cand and all(isinstance(e, dict) and "transform" in e for e in cand):
            entries = cand
            break
    if entries is None:
        raise UserError(f"{p}: no placed parts (parts[] with a mesh and a transform) to check the head "
                        f"against; give the layout.json or plan.json written by 'hybridfab layout' or "
                        f"'hybridfab plan'")
    out, cache = [], {}
    for i, e in enumerate(entries):
        name = f"{e.get('name', f'part{i}')}#{e.get('copy', 1)}"
        mesh = e.get("mesh")
        if not isinstance(mesh, str) or not mesh:
            raise UserError(f"{p}: part {name} has no mesh path")
        mp = Path(mesh) if Path(mesh).is_absolute() else p.parent / mesh
        m = np.asarray(e["transform"], float)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise UserError(f"{p}: part {name}: the transform must be a 4x4 matrix of finite numbers")
        if str(mp) not in cache:
            loaded = load_mesh(mp).mesh
            cache[str(mp)] = (np.asarray(loaded.vertices, float), np.asarray(loaded.faces))
        v, f = cache[str(mp)]
        vw = v @ m[:3, :3].T + m[:3, 3] + np.asarray(frame_offset_mm, float)
        out.append(placed_mesh(name, vw, f, spacing_mm))
    return out


# -- the check ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Contact:
    """A body of the head touching a part at a sample of the move on source ``line``."""

    line: int
    body: str
    part: str
    tip: tuple
    shank: bool = False          # the tool above its cutting end, on the part being carved

    def message(self) -> str:
        what = "tool shank (above the cutting end)" if self.shank else self.body
        return (f"{what} hits part {self.part!r} (tip at "
                f"{', '.join(f'{c:.2f}' for c in self.tip)} mm)")


@dataclass
class HeadCheck:
    """What was checked and what touched."""

    contacts: list
    samples: int
    margin_mm: float
    cutting_end_mm: float
    parts: list
    note: str
    #: when asked for: holder and spindle (those without a contact), {"distance_mm", "part",
    #: "line"} of their closest approach to any part (sampled: the true distance is at most
    #: ``margin_mm`` less); distance None when farther than :data:`CLEARANCE_CAP_MM`
    clearance: dict = field(default_factory=dict)


#: clearances are measured up to this far, mm
CLEARANCE_CAP_MM = 50.0


def _piece_distance(local: np.ndarray, kind: str, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(k,) distance of head-frame points to an (ungrown) piece, 0 inside."""
    d = local - centre
    if kind == "cylinder":
        radial = np.maximum(np.hypot(d[:, 0], d[:, 1]) - half[0], 0.0)
        return np.hypot(radial, np.maximum(np.abs(d[:, 2]) - half[2], 0.0))
    return np.linalg.norm(np.maximum(np.abs(d) - half, 0.0), axis=1)


def _clearance(body: Body, tip, R, sample_line, parts) -> dict:
    """Closest approach of ``body`` to any part over the samples: branch and bound over
    (sample, piece) pairs, ordered by the lower bound (nearest surface sample to the piece's
    centre minus its bounding radius)."""
    best, where = CLEARANCE_CAP_MM, None
    for c_head, half in _pieces(body, 0.0):
        centre = tip + np.einsum("nij,j->ni", R, c_head)
        rad = math.hypot(half[0], half[2]) if body.kind == "cylinder" else float(np.linalg.norm(half))
        for part in parts:
            dist, _ = part.tree.query(centre, k=1, distance_upper_bound=rad + best)
            lower = dist - rad
            order = np.argsort(lower)
            for s in order.tolist():
                if not lower[s] < best:
                    break
                idx = part.tree.query_ball_point(centre[s], rad + best)
                if not idx:
                    continue
                local = (part.points[idx] - tip[s]) @ R[s]
                d = float(_piece_distance(local, body.kind, c_head, half).min())
                if d < best:
                    best, where = d, (part.name, int(sample_line[s]))
    if where is None:
        return {"distance_mm": None, "part": None, "line": None}
    return {"distance_mm": best, "part": where[0], "line": where[1]}


def _sample_moves(j0: np.ndarray, j1: np.ndarray, lever_mm: float, sweep_mm: float):
    """Joint-space samples of moves j0 -> j1 ((m, 5) each): (samples (k, 5), move index (k,)),
    both ends included, no body point moving more than ``sweep_mm`` between two."""
    d = j1 - j0
    swept = np.linalg.norm(d[:, :3], axis=1) + lever_mm * (np.abs(d[:, 3]) + np.abs(d[:, 4]))
    n = np.maximum(np.ceil(swept / sweep_mm).astype(np.int64), 1)
    idx = np.repeat(np.arange(len(j0)), n + 1)
    start = np.r_[0, np.cumsum(n + 1)[:-1]]
    f = (np.arange(len(idx)) - np.repeat(start, n + 1)) / np.repeat(n, n + 1)
    return j0[idx] + f[:, None] * d[idx], idx


#: largest piece a body is cut into for the tree queries, mm (small pieces: tight bounding spheres)
PIECE_MM = 20.0


def _pieces(body: Body, margin: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The body cut into pieces, each (centre (3,), half extents (3,)) in the head frame, grown
    by ``margin``: a cylinder along its axis (half extents (r, r, hz)), a box in all three
    directions, no piece longer than :data:`PIECE_MM` (or the cylinder's diameter)."""
    length = body.z1 - body.z0
    if body.kind == "cylinder":
        step = max(2 * body.radius, PIECE_MM / 4)
        k = max(int(math.ceil(length / step)), 1)
        zs = np.linspace(body.z0, body.z1, k + 1)
        r = body.radius + margin
        return [(np.array([0.0, 0.0, (z0 + z1) / 2]), np.array([r, r, (z1 - z0) / 2 + margin]))
                for z0, z1 in zip(zs[:-1], zs[1:])]
    n = [max(int(math.ceil(e / PIECE_MM)), 1) for e in (2 * body.half_x, 2 * body.half_y, length)]
    edges = [np.linspace(-body.half_x, body.half_x, n[0] + 1), np.linspace(-body.half_y, body.half_y, n[1] + 1),
             np.linspace(body.z0, body.z1, n[2] + 1)]
    out = []
    for x0, x1 in zip(edges[0][:-1], edges[0][1:]):
        for y0, y1 in zip(edges[1][:-1], edges[1][1:]):
            for z0, z1 in zip(edges[2][:-1], edges[2][1:]):
                out.append((np.array([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2]),
                            np.array([(x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2]) + margin))
    return out


def _inside(local: np.ndarray, kind: str, centre: np.ndarray, half: np.ndarray, z_min: float) -> np.ndarray:
    """(k,) bool: head-frame points inside a grown piece, and at least ``z_min`` up the axis."""
    d = local - centre
    ok = (np.abs(d[:, 2]) <= half[2]) & (local[:, 2] >= z_min)
    if kind == "cylinder":
        return ok & (np.hypot(d[:, 0], d[:, 1]) <= half[0])
    return ok & (np.abs(d[:, 0]) <= half[0]) & (np.abs(d[:, 1]) <= half[1])


def check_joints(joints: np.ndarray, lines: np.ndarray, offset_mm, bodies: list[Body],
                 parts: list[PlacedMesh], *, depth_mm: float, spacing_mm: float = SPACING_MM,
                 sweep_mm: float = SWEEP_MM, axial_tol_mm: float = AXIAL_TOL_MM,
                 clearance: bool = False) -> HeadCheck:
    """Check the moves between consecutive joint rows (joints (n, 5), rad; ``lines`` (n,) the
    source line of the move into each row). The move into row 0 starts nowhere known: only its
    end pose is checked. ``clearance``: also measure the holder's and the spindle's closest
    approach to the parts (:attr:`HeadCheck.clearance`; costs several times the check itself
    when a body passes close to a part all along, as the holder over a carved dome)."""
    q = np.asarray(joints, float)
    lines = np.asarray(lines)
    cut_end = depth_mm + axial_tol_mm
    rho = covering_radius(spacing_mm)
    arm = {b.name: float(np.linalg.norm(offset_mm)) + math.hypot(b.half_width, b.z1) for b in bodies}
    lever = max(arm.values(), default=0.0)
    margins = {b.name: rho + sweep_mm * arm[b.name] / lever / 2 for b in bodies}
    margin = max(margins.values(), default=rho)
    if len(q) == 0 or not parts:
        return HeadCheck([], 0, margin, cut_end, [p.name for p in parts], "")
    samples, move = _sample_moves(np.r_[q[:1], q[:-1]], q, lever, sweep_mm)
    sample_line = lines[move]
    tip, R = head_frames(samples, offset_mm)
    # the part being carved: the one nearest to the tip
    near = np.stack([p.tree.query(tip, k=1)[0] for p in parts])          # (parts, samples)
    carved = np.argmin(near, axis=0)
    tool = next((b for b in bodies if b.name == "tool"), None)
    reach = 0.0 if tool is None else tool.radius + margins["tool"] + cut_end + rho
    carved = np.where(near[carved, np.arange(len(tip))] <= reach, carved, -1)
    found: dict[tuple, Contact] = {}
    for body in bodies:
        for c_head, half in _pieces(body, margins[body.name]):
            centre = tip + np.einsum("nij,j->ni", R, c_head)
            if body.kind == "cylinder":
                rad, inner = math.hypot(half[0], half[2]), min(half[0], half[2])
            else:
                rad, inner = float(np.linalg.norm(half)), float(half.min())
            for k, part in enumerate(parts):
                dist, _ = part.tree.query(centre, k=1, distance_upper_bound=rad)
                hits = np.flatnonzero(dist <= rad)
                # one contact per (line, body, part) is reported: skip the lines already found
                hits = [s for s in hits.tolist() if (int(sample_line[s]), body.name, part.name) not in found]
                shank_of = {s: body.name == "tool" and carved[s] == k for s in hits}
                # a surface sample inside the piece's inscribed sphere is a contact outright
                sure = [s for s in hits if dist[s] <= inner and not shank_of[s]]
                for s in sure:
                    key = (int(sample_line[s]), body.name, part.name)
                    found.setdefault(key, Contact(key[0], body.name, part.name, tuple(float(c) for c in tip[s])))
                rest = [s for s in hits if (int(sample_line[s]), body.name, part.name) not in found]
                if not rest:
                    continue
                groups = part.tree.query_ball_point(centre[rest], rad)
                for s, idx in zip(rest, groups):
                    key = (int(sample_line[s]), body.name, part.name)
                    if key in found or not idx:
                        continue
                    local = (part.points[idx] - tip[s]) @ R[s]
                    z_min = cut_end if shank_of[s] else -math.inf
                    if _inside(local, body.kind, c_head, half, z_min).any():
                        found[key] = Contact(key[0], body.name, part.name, tuple(float(c) for c in tip[s]),
                                             shank_of[s])
    contacts = sorted(found.values(), key=lambda c: (c.line, c.body, c.part))
    gaps = {} if not clearance else {b.name: _clearance(b, tip, R, sample_line, parts) for b in bodies
                                     if b.name != "tool" and not any(c.body == b.name for c in contacts)}
    grown = ", ".join(f"{k} {v:.2f}" for k, v in margins.items())
    note = (f"head bodies (tool, holder, spindle) checked against {len(parts)} placed part(s) at "
            f"{len(samples)} joint-space samples (<= {sweep_mm:g} mm of body travel apart), every surface "
            f"point within {rho:.2f} mm of a sample, bodies grown by (mm) {grown}; the tool may touch the "
            f"carved part only up to {cut_end:.2f} mm above its tip")
    return HeadCheck(contacts, len(samples), max(margins.values(), default=rho), cut_end,
                     [p.name for p in parts], note, gaps)


# -- a parsed program --------------------------------------------------------------------------


def program_depth_mm(lines: list[str]) -> float | None:
    """The groove depth a ``hybridfab carve`` program states in its header comment
    (``(... depth 0.3 mm)``), or None."""
    import re

    for text in lines[:40]:
        m = re.search(r"\(.*\bdepth ([0-9]*\.?[0-9]+) mm", text)
        if m:
            return float(m.group(1))
    return None


def program_joints(parsed, machine) -> tuple[np.ndarray, np.ndarray]:
    """(joints (n, 5) X, Y, Z mm, theta_z, theta_y rad, source lines (n,)) of the motion rows of
    a parsed 5-axis program, with the profile's rotary words for theta_y and theta_z."""
    from hybridfab.gcode.moves import Kind

    m = parsed.moves
    rows = np.flatnonzero(m.kind != Kind.OTHER)
    b_word, c_word = (w.upper() for w in machine.subtractive.rotary_axes)
    col = {ax: k for k, ax in enumerate("ABC")}
    rot = parsed.rotary_deg[rows]
    ty = np.radians(rot[:, col[b_word]]) if b_word in col else np.zeros(len(rows))
    tz = np.radians(rot[:, col[c_word]]) if c_word in col else np.zeros(len(rows))
    return np.c_[m.end[rows], tz, ty], m.line[rows]


def check_program(parsed, machine, parts: list[PlacedMesh], *, depth_mm: float | None = None,
                  spacing_mm: float = SPACING_MM, sweep_mm: float = SWEEP_MM) -> HeadCheck:
    """:func:`check_joints` on a parsed 5-axis program; the depth from the program's header
    when not given (0 when it states none: then only the axial tolerance may cut)."""
    sub = machine.subtractive
    stated = program_depth_mm(parsed.lines)
    depth = depth_mm if depth_mm is not None else (stated if stated is not None else 0.0)
    if not (math.isfinite(depth) and depth >= 0):
        raise UserError(f"the groove depth must be zero or a positive number of mm, got {depth}")
    q, lines = program_joints(parsed, machine)
    res = check_joints(q, lines, sub.tool_offset_mm, head_bodies(sub.bodies), parts, depth_mm=depth,
                       spacing_mm=spacing_mm, sweep_mm=sweep_mm)
    if depth_mm is None:
        res.note += (f" (groove depth {depth:g} mm from the program's header)" if stated is not None else
                     " (the program states no groove depth and none was given: depth 0)")
    res.note += "; the move into the first position starts nowhere known, only its end is checked"
    return res
