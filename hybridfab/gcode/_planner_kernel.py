"""The compiled kernel of :mod:`hybridfab.gcode.planner_fast` (imported lazily: numba is heavy)."""

from __future__ import annotations

import math

import numpy as np

from formulations._jit import njit
from hybridfab.gcode.planner import MIN_PLANNER_SPEED, PREVIOUS_FEEDRATE_THRESHOLD, QUEUE, REFRESH

SKIP, SYNC, MOVE = 0, 1, 2
_jit = njit(nogil=True)


@_jit
def allowable(accel, target, distance):
    return math.sqrt(max(0.0, target * target + 2.0 * accel * distance))


@_jit
def trapezoid(i, dist, acc, cru, ent, ext, acc_until, dec_after, peak, vc):
    a, L = acc[i], dist[i]
    v0, v1 = ent[i], ext[i]
    d_acc = max(0.0, (vc * vc - v0 * v0) / (2 * a))
    d_dec = max(0.0, (vc * vc - v1 * v1) / (2 * a))
    cruise_d = L - d_acc - d_dec
    if cruise_d < 0.0:
        d_acc = min(max((2 * a * L - v0 * v0 + v1 * v1) / (4 * a), 0.0), L)
        peak[i] = math.sqrt(max(0.0, v0 * v0 + 2 * a * d_acc))
        acc_until[i] = d_acc
        dec_after[i] = d_acc
    else:
        peak[i] = vc
        acc_until[i] = d_acc
        dec_after[i] = d_acc + cruise_d


@_jit
def block_time(i, dist, acc, ent, acc_until, dec_after, peak):
    a, v0, vp = acc[i], ent[i], peak[i]
    t_acc = (math.sqrt(max(0.0, v0 * v0 + 2 * a * acc_until[i])) - v0) / a
    cruise_d = dec_after[i] - acc_until[i]
    t_cruise = cruise_d / vp if vp > 0 else 0.0
    d_dec = dist[i] - dec_after[i]
    t_dec = (vp - math.sqrt(max(0.0, vp * vp - 2 * a * d_dec))) / a
    return t_acc + t_cruise + t_dec


@_jit
def plan(d, feed_in, action, travel, lim_id, table, lookahead, times):
    """Add every row's planned time to ``times``; the reference's add_move / calculate in one loop.

    table columns: 0-3 max feed XYZE, 4-7 max accel, 8-11 jerk, 12 accel print, 13 travel,
    14 retract, 15 min travel rate, 16 min extruding rate, 17 corner model (0 jerk, 1 junction
    deviation, 2 klipper), 18 JD, 19 square corner velocity, 20 minimum cruise ratio.
    lookahead : 0 prusaslicer25 (forward then reverse pass), 1 marlin (reverse then forward).
    """
    n = d.shape[0]
    row = np.empty(n, np.int64)
    dist = np.empty(n)
    acc = np.empty(n)
    cru = np.empty(n)
    ent = np.empty(n)
    ext = np.empty(n)
    max_ent = np.empty(n)
    safe_v = np.empty(n)
    nominal = np.empty(n, np.bool_)
    recalc = np.empty(n, np.bool_)
    acc_until = np.empty(n)
    dec_after = np.empty(n)
    peak = np.empty(n)
    head = 0
    tail = 0
    prev_feed = 0.0
    prev_axis = np.zeros(4)
    prev_safe = 0.0
    prev_unit = np.zeros(4)
    has_unit = False
    prev_dist = 0.0
    prev_accel = 0.0
    axis = np.zeros(4)
    u = np.zeros(4)
    ju = np.zeros(4)
    for r in range(n + 1):
        if r < n:
            act = action[r]
            if act == SKIP:
                continue
            L = table[lim_id[r]]
        else:
            act = SYNC
            L = table[lim_id[n - 1]] if n > 0 else table[0]
        keep = 0
        if act == MOVE:
            dx, dy, dz, de = d[r, 0], d[r, 1], d[r, 2], d[r, 3]
            sq = dx * dx + dy * dy + dz * dz
            if sq == 0.0 and de == 0.0:
                continue
            distance = math.sqrt(sq) if sq > 0.0 else abs(de)
            inv = 1.0 / distance
            e_only = sq == 0.0
            f = feed_in[r]
            mr = L[15] if de == 0.0 else L[16]
            feed = mr if mr > f else f
            for k in range(4):
                axis[k] = feed * d[r, k] * inv
            factor = 1.0
            for k in range(4):
                av = abs(axis[k])
                if av != 0.0 and L[k] != 0.0:
                    factor = min(factor, L[k] / av)
            cruise = factor * feed
            if factor < 1.0:
                for k in range(4):
                    axis[k] = axis[k] * factor
            if travel[r]:
                accel = L[13]
            elif e_only:
                accel = L[14]
            else:
                accel = L[12]
            for k in range(4):
                scale = abs(d[r, k]) * inv
                if accel * scale > L[4 + k]:
                    accel = L[4 + k] / scale
            model = int(L[17])
            safe = cruise
            if model == 0:
                for k in range(4):
                    if abs(axis[k]) > L[8 + k]:
                        safe = min(safe, L[8 + k])
            else:
                safe = 0.0
            queued = tail > head
            if model == 0:
                vj = safe
                if queued and prev_feed > PREVIOUS_FEEDRATE_THRESHOLD:
                    larger = prev_feed > cruise
                    smaller_factor = cruise / prev_feed if larger else prev_feed / cruise
                    vj = cruise if larger else prev_feed
                    v_factor = 1.0
                    limited = False
                    for k in range(4):
                        v_exit = prev_axis[k]
                        v_entry = axis[k]
                        if larger:
                            v_exit *= smaller_factor
                        if limited:
                            v_exit *= v_factor
                            v_entry *= v_factor
                        if v_exit > v_entry:
                            if v_entry > 0.0 or v_exit < 0.0:
                                jerk = v_exit - v_entry
                            else:
                                jerk = max(v_exit, -v_entry)
                        else:
                            if v_entry < 0.0 or v_exit > 0.0:
                                jerk = v_entry - v_exit
                            else:
                                jerk = max(-v_exit, v_entry)
                        j = L[8 + k]
                        if jerk > j:
                            v_factor *= j / jerk
                            limited = True
                    if limited:
                        vj *= v_factor
                    threshold = vj * 0.99
                    if prev_safe > threshold and safe > threshold:
                        vj = safe
            else:
                for k in range(4):
                    u[k] = d[r, k] * inv
                if not queued or not has_unit:
                    vj = 0.0
                else:
                    cos_t = 0.0
                    for k in range(4):
                        cos_t += u[k] * prev_unit[k]
                    cos_t = -cos_t
                    if cos_t > 0.999999:
                        vj = MIN_PLANNER_SPEED
                    elif cos_t < -0.999999:
                        vj = min(cruise, prev_feed)
                    else:
                        nn = 0.0
                        for k in range(4):
                            ju[k] = u[k] - prev_unit[k]
                            nn += ju[k] * ju[k]
                        nn = math.sqrt(nn)
                        a_j = accel
                        for k in range(4):
                            c = abs(ju[k]) / nn
                            if c > 0:
                                a_j = min(a_j, L[4 + k] / c)
                        s = math.sqrt(max(0.0, 0.5 * (1.0 - cos_t)))
                        if model == 2:
                            jd = L[19] * L[19] * (math.sqrt(2.0) - 1.0) / L[12]
                            r_jd = s / (1.0 - s)
                            cos_half = math.sqrt(max(0.0, 0.5 * (1.0 + cos_t)))
                            tan_half = s / cos_half
                            v2 = min(r_jd * jd * accel, r_jd * jd * prev_accel,
                                     distance * accel * tan_half, prev_dist * prev_accel * tan_half,
                                     cruise * cruise, prev_feed * prev_feed)
                            vj = math.sqrt(max(0.0, v2))
                        else:
                            v2 = a_j * L[18] * s / (1.0 - s)
                            if distance < 1.0 and cos_t < -0.7071:
                                theta = math.acos(max(-1.0, min(1.0, -cos_t)))
                                if theta > 0:
                                    v2 = min(v2, distance * a_j / theta)
                            vj = min(math.sqrt(v2), cruise, prev_feed)
            b = tail
            row[b] = r
            dist[b] = distance
            acc[b] = accel
            cru[b] = cruise
            v_allow = allowable(accel, safe, distance)
            ent[b] = min(vj, v_allow)
            ext[b] = safe
            max_ent[b] = vj
            safe_v[b] = safe
            nominal[b] = cruise <= v_allow
            recalc[b] = True
            trapezoid(b, dist, acc, cru, ent, ext, acc_until, dec_after, peak, cruise)
            prev_feed = cruise
            prev_safe = safe
            for k in range(4):
                prev_axis[k] = axis[k]
                prev_unit[k] = d[r, k] * inv
            has_unit = True
            prev_dist = distance
            prev_accel = accel
            tail += 1
            if tail - head <= REFRESH:
                continue
            keep = QUEUE
        # -- calculate(keep) over the queue [head, tail)
        m = tail - head
        if m == 0:
            continue
        for sweep in range(2):
            forward = (sweep == 0) == (lookahead == 0)
            if forward:
                for i in range(head, tail - 1):
                    p, c = i, i + 1
                    if not nominal[p] and ent[p] < ent[c]:
                        if lookahead == 0:
                            v = min(ent[c], allowable(acc[p], ent[p], dist[p]))
                            if ent[c] != v:
                                ent[c] = v
                                recalc[c] = True
                        else:
                            v = allowable(acc[p], ent[p], dist[p])
                            if v < ent[c]:
                                ent[c] = v
                                recalc[c] = True
            else:
                for i in range(tail - 1, head, -1):
                    c, nx = i - 1, i
                    if lookahead == 0:
                        if ent[c] != max_ent[c]:
                            if not nominal[c] and max_ent[c] > ent[nx]:
                                ent[c] = min(max_ent[c], allowable(acc[c], ent[nx], dist[c]))
                            else:
                                ent[c] = max_ent[c]
                            recalc[c] = True
                    else:
                        if ent[c] != max_ent[c] or recalc[nx]:
                            if nominal[c]:
                                v = max_ent[c]
                            else:
                                v = min(max_ent[c], allowable(acc[c], ent[nx], dist[c]))
                            if ent[c] != v:
                                ent[c] = v
                                recalc[c] = True
        for i in range(head, tail - 1):
            if recalc[i] or recalc[i + 1]:
                ext[i] = ent[i + 1]
                trapezoid(i, dist, acc, cru, ent, ext, acc_until, dec_after, peak, cru[i])
                recalc[i] = False
        last = tail - 1
        ext[last] = safe_v[last]
        trapezoid(last, dist, acc, cru, ent, ext, acc_until, dec_after, peak, cru[last])
        recalc[last] = False
        mcr = L[20] if int(L[17]) == 2 else 0.0
        n_commit = m - keep
        for i in range(head, head + n_commit):
            if mcr > 0:
                v2 = 0.5 * (ent[i] * ent[i] + ext[i] * ext[i]) + (1.0 - mcr) * acc[i] * dist[i]
                if peak[i] * peak[i] > v2 + 1e-12:
                    trapezoid(i, dist, acc, cru, ent, ext, acc_until, dec_after, peak, math.sqrt(v2))
            times[row[i]] += block_time(i, dist, acc, ent, acc_until, dec_after, peak)
        head += n_commit
    return times
