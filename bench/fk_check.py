"""An independent collision check of 5-axis carve programs against the placed printed parts.

Written apart from :mod:`hybridfab.gcode.head_collision` to cross-check it: it shares only the
profile (body sizes, tool-tip offset, rotary words) and the profile's forward kinematics
(:func:`hybridfab.kinematics.rotation`). Everything else is its own:

* the program is read by a small RS274 reader of its own (G0/G1 with X Y Z and the two rotary
  words, modal, comments dropped), not by :mod:`hybridfab.gcode.parser`;
* every move is interpolated linearly in joint space, as a controller does, in steps such that
  no point of the head moves more than ``step_mm``;
* the bodies are exact solids (two finite cylinders and a box in the head frame) and the parts
  are points on their meshes' triangles (:func:`surface_points`: every surface point is within
  ``surface_mm`` of one): the signed
  distance of every nearby point to every body is computed analytically at every pose
  (negative inside);
* a body wholly inside a part has no surface point in it: the bodies' axis points are also
  tested at every pose, signed by the nearest surface point's face normal.

Only the tool's cutting end may touch the part being carved (the part nearest to the tip): the
tool up to ``depth + axial_tol_mm`` above its tip. Anything else inside a part is a contact.
Clearances: the smallest distance from the holder and the spindle to any part's surface
surface points over all poses (up to ``cap_mm``).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")


@dataclass(frozen=True)
class Solid:
    """A body of the head in the head frame (tip at the origin, +z up the tool axis)."""

    name: str
    kind: str               # "cylinder" | "box"
    z0: float
    z1: float
    radius: float = 0.0
    hx: float = 0.0
    hy: float = 0.0

    @property
    def bound_radius(self) -> float:
        """Radius of a sphere about the body's centre that holds it."""
        side = self.radius if self.kind == "cylinder" else math.hypot(self.hx, self.hy)
        return math.hypot(side, (self.z1 - self.z0) / 2)


def solids(machine) -> list[Solid]:
    """tool, holder, spindle from the profile's ``[subtractive.bodies]``."""
    b = machine.subtractive.bodies
    t1 = b.tool_length_mm
    h1 = t1 + b.holder_length_mm
    return [Solid("tool", "cylinder", 0.0, t1, radius=b.tool_diameter_mm / 2),
            Solid("holder", "cylinder", t1, h1, radius=b.holder_diameter_mm / 2),
            Solid("spindle", "box", h1, h1 + b.spindle_z_mm, hx=b.spindle_x_mm / 2, hy=b.spindle_y_mm / 2)]


@dataclass(frozen=True)
class Piece:
    """A slice of a body: a cylinder of ``radius`` about the axis from ``lo[2]`` to ``hi[2]``
    (kind "cylinder"), or the box ``lo`` .. ``hi`` (kind "box"), head frame. The body is the
    union of its pieces, so its distance to a point outside is the smallest piece distance."""

    kind: str
    lo: tuple
    hi: tuple
    radius: float = 0.0

    @property
    def centre(self) -> np.ndarray:
        return (np.asarray(self.lo) + np.asarray(self.hi)) / 2

    @property
    def bound_radius(self) -> float:
        half = (np.asarray(self.hi) - np.asarray(self.lo)) / 2
        return math.hypot(self.radius, half[2]) if self.kind == "cylinder" else float(np.linalg.norm(half))


def pieces(s: Solid, size_mm: float = 40.0) -> list[Piece]:
    """The solid cut into slices no longer than its radius (cylinders) or ``size_mm`` cubes
    (boxes), so that each slice's bounding sphere is tight."""
    if s.kind == "cylinder":
        k = max(int(math.ceil((s.z1 - s.z0) / max(s.radius, 1.0))), 1)
        zs = np.linspace(s.z0, s.z1, k + 1)
        return [Piece("cylinder", (0.0, 0.0, a), (0.0, 0.0, b), s.radius) for a, b in zip(zs[:-1], zs[1:])]
    cuts = [np.linspace(-h, h, max(int(math.ceil(2 * h / size_mm)), 1) + 1) for h in (s.hx, s.hy)]
    cuts.append(np.linspace(s.z0, s.z1, max(int(math.ceil((s.z1 - s.z0) / size_mm)), 1) + 1))
    return [Piece("box", (x0, y0, z0), (x1, y1, z1))
            for x0, x1 in zip(cuts[0][:-1], cuts[0][1:]) for y0, y1 in zip(cuts[1][:-1], cuts[1][1:])
            for z0, z1 in zip(cuts[2][:-1], cuts[2][1:])]


def signed_distance(local: np.ndarray, s) -> np.ndarray:
    """(k,) signed distance of head-frame points to a :class:`Solid` or :class:`Piece`
    (negative inside)."""
    if isinstance(s, Solid):
        lo = (-s.hx, -s.hy, s.z0)
        hi = (s.hx, s.hy, s.z1)
        s = Piece(s.kind, lo, hi, s.radius)
    c = s.centre
    half = (np.asarray(s.hi) - np.asarray(s.lo)) / 2
    if s.kind == "cylinder":
        q = np.c_[np.hypot(local[:, 0], local[:, 1]) - s.radius, np.abs(local[:, 2] - c[2]) - half[2]]
    else:
        q = np.abs(local - c) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def read_program(text: str, rotary_axes=("B", "C")) -> tuple[np.ndarray, np.ndarray]:
    """(joints (n, 5): X, Y, Z mm, theta_z, theta_y rad; source line numbers (n,), 1-based) of
    the G0/G1 moves; the first move must set all five axes (the writer states them all)."""
    b_word, c_word = (w.upper() for w in rotary_axes)
    state = {k: None for k in ("X", "Y", "Z", b_word, c_word)}
    motion = None
    rows, lines = [], []
    for n, raw in enumerate(text.splitlines(), start=1):
        code = re.sub(r"\([^)]*\)", " ", raw.split(";", 1)[0])
        words = [(w.upper(), float(v)) for w, v in WORD.findall(code)]
        moved = False
        for w, v in words:
            if w == "G" and v in (0.0, 1.0):
                motion = int(v)
            elif w == "G" and v in (2.0, 3.0):
                raise ValueError(f"line {n}: arcs (G2/G3) are not read by this check")
            elif w in state:
                state[w] = v
                moved = True
        if moved and motion is not None:
            if any(v is None for v in state.values()):
                raise ValueError(f"line {n}: the first move does not set all of X Y Z {b_word} {c_word}")
            rows.append([state["X"], state["Y"], state["Z"], math.radians(state[c_word]),
                         math.radians(state[b_word])])
            lines.append(n)
    return np.array(rows, float).reshape(-1, 5), np.array(lines, np.int64)


@dataclass
class Part:
    name: str
    mesh: object            # trimesh, machine frame
    points: np.ndarray      # surface points (every surface point within spacing of one)
    normals: np.ndarray     # their faces' outward normals
    spacing: float
    tree: object


def surface_points(vertices: np.ndarray, faces: np.ndarray, spacing_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(points (k, 3), their faces' unit normals (k, 3)) covering every triangle: from the
    corner C opposite its longest edge AB, the grid ``C + i/na (A - C) + j/nb (B - C)`` with
    ``na = ceil(|CA| / s)``, ``nb = ceil(|CB| / s)`` (cells at most s along each side, so a
    point of a whole cell is within s of a corner), and AB sampled at most s apart for the cells
    it cuts: every surface point is within ``spacing_mm`` of a point. About one point per
    ``s^2 / 2`` of area for slivers too (the two short edges span the grid)."""
    tri = np.asarray(vertices, float)[np.asarray(faces, np.int64)]
    e = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)          # edge k: corner k -> k + 1
    k = np.argmax(e, axis=1)
    c = tri[np.arange(len(tri)), (k + 2) % 3]
    a = tri[np.arange(len(tri)), k] - c
    b = tri[np.arange(len(tri)), (k + 1) % 3] - c
    nrm = np.cross(a, b)
    ln = np.linalg.norm(nrm, axis=1)
    ok = ln > 0
    nrm = nrm / np.where(ln > 0, ln, 1.0)[:, None]
    na = np.maximum(np.ceil(np.linalg.norm(a, axis=1) / spacing_mm).astype(np.int64), 1)
    nb = np.maximum(np.ceil(np.linalg.norm(b, axis=1) / spacing_mm).astype(np.int64), 1)
    nab = np.maximum(np.ceil(e.max(axis=1) / spacing_mm).astype(np.int64), 1)
    pts, nrms = [], []
    # triangles no longer than s: their corners cover them (the mesh's vertices, once each, with
    # the mean normal of those triangles)
    small = ok & (e.max(axis=1) <= spacing_mm)
    if small.any():
        f = np.asarray(faces, np.int64)[small]
        vn = np.zeros((len(vertices), 3))
        np.add.at(vn, f.ravel(), np.repeat(nrm[small], 3, axis=0))
        used = np.unique(f)
        vl = np.linalg.norm(vn[used], axis=1)
        pts.append(np.asarray(vertices, float)[used])
        nrms.append(vn[used] / np.where(vl > 0, vl, 1.0)[:, None])
        ok = ok & ~small
    keys = np.unique(np.c_[na, nb, nab][ok], axis=0)
    for ka, kb, kab in keys.tolist():
        sel = np.flatnonzero(ok & (na == ka) & (nb == kb) & (nab == kab))
        ij = np.array([(i / ka, j / kb) for i in range(ka + 1) for j in range(kb + 1) if i / ka + j / kb <= 1 + 1e-12])
        t = np.arange(kab + 1) / kab
        ij = np.r_[ij, np.c_[1 - t, t]]                            # the edge AB
        pts.append((c[sel, None, :] + ij[None, :, :1] * a[sel, None, :] + ij[None, :, 1:] * b[sel, None, :])
                   .reshape(-1, 3))
        nrms.append(np.repeat(nrm[sel], len(ij), axis=0))
    p, n = np.concatenate(pts), np.concatenate(nrms)
    _, first = np.unique(np.round(p, 6), axis=0, return_index=True)      # shared corners and edges once
    return p[first], n[first]


def part(name: str, mesh, surface_mm: float = 1.0) -> Part:
    """A placed mesh (machine frame) as its :func:`surface_points` at ``surface_mm``."""
    from scipy.spatial import cKDTree

    v, nrm = surface_points(mesh.vertices, mesh.faces, surface_mm)
    return Part(name, mesh, v, nrm, surface_mm, cKDTree(v))


def placed_parts(path, frame_offset_mm=(0.0, 0.0, 0.0)) -> list[tuple[str, object]]:
    """(name#copy, trimesh in the machine frame) of every placed part of a layout.json /
    plan.json (``parts[]`` or ``layout.parts[]`` with mesh and transform)."""
    import trimesh

    p = Path(path)
    data = json.loads(p.read_text(encoding="utf-8"))
    # a plan.json's own parts[] are the printed parts (no mesh): the placed ones are layout.parts[]
    cands = [data.get("parts") or [], (data.get("layout") or {}).get("parts") or []]
    entries = next((c for c in cands if c and all("mesh" in e for e in c)), [])
    out = []
    for e in entries:
        mp = Path(e["mesh"]) if Path(e["mesh"]).is_absolute() else p.parent / e["mesh"]
        m = trimesh.load(mp, force="mesh")
        t = np.array(e["transform"], float)
        t[:3, 3] += np.asarray(frame_offset_mm, float)
        m.apply_transform(t)
        out.append((f"{e['name']}#{e.get('copy', 1)}", m))
    return out


@dataclass
class Verdict:
    contacts: list                 # {"line", "body", "part", "depth_mm"} per (line, body, part)
    clearance: dict                # holder / spindle: {"distance_mm", "part", "line"}
    poses: int
    note: str
    shank_mm: float                # the tool may touch the carved part up to this far above the tip
    extra: dict = field(default_factory=dict)

    @property
    def clear(self) -> bool:
        return not self.contacts


def _interpolate(q: np.ndarray, lines: np.ndarray, lever: float, step_mm: float):
    if len(q) < 2:
        return q, lines
    d = np.diff(q, axis=0)
    travel = np.maximum(np.linalg.norm(d[:, :3], axis=1), lever * np.abs(d[:, 3:]).sum(axis=1))
    n = np.maximum(np.ceil(travel / step_mm).astype(np.int64), 1)
    out, ln = [q[:1]], [lines[:1]]
    for k in range(len(d)):
        f = (np.arange(1, n[k] + 1) / n[k])[:, None]
        out.append(q[k] + f * d[k])
        ln.append(np.full(n[k], lines[k + 1]))
    return np.concatenate(out), np.concatenate(ln)


def check(text: str, machine, meshes, *, depth_mm: float, surface_mm: float = 1.0, step_mm: float = 0.5,
          axial_tol_mm: float = 0.2, cap_mm: float = 30.0, clearance_mm: float = 2.0,
          clearance_step_mm: float = 2.0, parts: list[Part] | None = None,
          coarse: list[Part] | None = None) -> Verdict:
    """The program's moves against ``meshes`` ((name, trimesh) in the machine frame), or
    ``parts`` / ``coarse`` built once with :func:`part` (at ``surface_mm`` and ``clearance_mm``);
    see the module doc. The clearances are measured on the parts gridded at
    ``clearance_mm`` at poses about ``clearance_step_mm`` of head travel apart: each is at most
    ``clearance_mm + clearance_step_mm / 2`` above the true one."""
    from hybridfab.kinematics import rotation

    sub = machine.subtractive
    bodies = solids(machine)
    if parts is None:
        parts = [part(n, m, surface_mm) for n, m in meshes]
    if coarse is None:
        coarse = [part(n, m, clearance_mm) for n, m in meshes] if meshes is not None else parts
    q, lines = read_program(text, sub.rotary_axes)
    offset = np.asarray(sub.tool_offset_mm, float)
    lever = float(np.linalg.norm(offset)) + max(math.hypot(s.radius or math.hypot(s.hx, s.hy), s.z1) for s in bodies)
    q, lines = _interpolate(q, lines, lever, step_mm)
    stride = max(int(round(clearance_step_mm / step_mm)), 1)
    R = rotation(q[:, 3], q[:, 4])
    tip = q[:, :3] + R @ offset
    shank = depth_mm + axial_tol_mm
    near = np.stack([p.tree.query(tip)[0] for p in parts]) if parts else np.zeros((0, len(q)))
    carved = np.argmin(near, axis=0) if parts else np.zeros(len(q), int)
    contacts: dict = {}
    clearance = {}
    for s in bodies:
        best = (cap_mm, None, None)
        for pc in pieces(s):
            centre = tip + R @ pc.centre
            rad = pc.bound_radius
            for k, p in enumerate(parts):
                # contacts: every surface point within the piece's bounding sphere, at every pose
                d_near, _ = p.tree.query(centre, distance_upper_bound=rad)
                near_poses = np.flatnonzero(np.isfinite(d_near))
                groups = p.tree.query_ball_point(centre[near_poses], rad) if len(near_poses) else []
                sizes = np.fromiter((len(g) for g in groups), np.int64, len(groups))
                if sizes.sum():
                    pose = np.repeat(near_poses, sizes)
                    idx = np.concatenate([np.asarray(g, np.int64) for g in groups if g])
                    local = np.einsum("kji,kj->ki", R[pose], p.points[idx] - tip[pose])
                    sd = signed_distance(local, pc)
                    inside = sd < 0
                    if s.name == "tool":
                        inside &= (carved[pose] != k) | (local[:, 2] > shank)
                    if inside.any():
                        deep = np.zeros(len(tip))
                        np.maximum.at(deep, pose[inside], -sd[inside])
                        hit = np.flatnonzero(deep > 0)
                        by_line = np.zeros(int(lines.max()) + 1)
                        np.maximum.at(by_line, lines[hit], deep[hit])
                        for ln in np.flatnonzero(by_line).tolist():
                            key = (ln, s.name, p.name)
                            contacts[key] = max(contacts.get(key, 0.0), float(by_line[ln]))
                if s.name == "tool":
                    continue
                # clearance, on the coarser grid at every ``stride``-th pose: the nearest
                # surface point to the piece's centre gives an upper bound at every pose, its distance
                # minus the bounding radius a lower bound; the poses whose lower bound beats the
                # best so far are measured exactly, nearest first
                pcoarse = coarse[k]
                sel = np.arange(0, len(tip), stride)
                d0, j0 = pcoarse.tree.query(centre[sel], distance_upper_bound=rad + best[0])
                if not np.isfinite(d0).any():
                    continue
                sel, d0, j0 = sel[np.isfinite(d0)], d0[np.isfinite(d0)], j0[np.isfinite(d0)]
                upper = signed_distance(np.einsum("kji,kj->ki", R[sel], pcoarse.points[j0] - tip[sel]), pc)
                i = int(np.argmin(upper))
                if upper[i] < best[0]:
                    best = (float(upper[i]), p.name, int(lines[sel[i]]))
                lower = d0 - rad
                order = np.argsort(lower)
                for c0 in range(0, len(order), 64):
                    block = order[c0:c0 + 64]
                    block = block[lower[block] < best[0]]
                    if not len(block):
                        break
                    groups = pcoarse.tree.query_ball_point(centre[sel[block]], rad + best[0])
                    sizes = np.fromiter((len(g) for g in groups), np.int64, len(groups))
                    if not sizes.sum():
                        continue
                    pose = np.repeat(sel[block], sizes)
                    idx = np.concatenate([np.asarray(g, np.int64) for g in groups if g])
                    sd = signed_distance(np.einsum("kji,kj->ki", R[pose], pcoarse.points[idx] - tip[pose]), pc)
                    m = int(np.argmin(sd))
                    if sd[m] < best[0]:
                        best = (float(sd[m]), p.name, int(lines[pose[m]]))
        if s.name != "tool":
            clearance[s.name] = {"distance_mm": None if best[1] is None else max(best[0], 0.0),
                                 "part": best[1], "line": best[2]}
    # a body wholly inside a part has no surface point in it: its axis points, signed by the
    # nearest surface point's face normal (the surface points near the axis are tested above)
    swallowed = 0
    for s in bodies:
        zs = np.linspace(s.z0, s.z1, 9)
        if s.name == "tool":
            zs = zs[zs > shank]
        pts = (tip[:, None, :] + R[:, :, 2][:, None, :] * zs[None, :, None]).reshape(-1, 3)
        for p in parts:
            d, j = p.tree.query(pts)
            inward = np.einsum("ij,ij->i", pts - p.points[j], p.normals[j]) < 0
            deep = inward & (d > 2 * p.spacing)
            if deep.any():
                # the nearest point's face normal can mislead beside an edge: confirm by rays
                deep[deep] = p.mesh.contains(pts[deep])
            for i in np.unique(np.flatnonzero(deep) // len(zs)).tolist():
                key = (int(lines[i]), s.name, p.name)
                if key not in contacts:
                    contacts[key] = float("nan")        # inside, depth not measured
                    swallowed += 1
    found = [{"line": ln, "body": b, "part": pn, "depth_mm": d} for (ln, b, pn), d in sorted(contacts.items())]
    note = (f"independent check: {len(q)} joint-space poses (<= {step_mm:g} mm of head travel apart), exact "
            f"cylinder/box bodies against {len(parts)} part(s) gridded at <= {surface_mm:g} mm; "
            f"the tool may touch the carved part up to {shank:.2f} mm above its tip; clearances within "
            f"{clearance_mm + clearance_step_mm / 2:.1f} mm (up to {cap_mm:g} mm)")
    return Verdict(found, clearance, len(q), note, shank, {"swallowed": swallowed})
