"""Helpers shared by the exact TSP solvers (mtz, circuit, dfj): backend option checks, honest
bounds, and a feasible tour when a model stops before it has one (subtour patching, nearest
neighbour). Not a solver module (the leading underscore keeps the registry from loading it)."""

from __future__ import annotations

import math

import numpy as np

from formulations.tsp.model_data import ArcData, cycles_of, tour_from_successors
from solvers.base import Raw
from solvers.result import Status, StopReason

#: time kept back from a backend's limit for decoding and building the Result, s
DECODE_MARGIN_S = 0.05


def backend_options(options, known: dict, solver: str) -> dict:
    """``options.backend`` merged over ``known`` defaults (keys checked by ``Solver.solve``)."""
    return {**known, **options.backend}


def integer_bound(bound: float, data: ArcData) -> float:
    """With integer costs every tour length is an integer, so a bound rounds up."""
    if data.integer and math.isfinite(bound):
        return float(math.ceil(bound - 1e-6))
    return float(bound)


def _arc_cost(data: ArcData) -> np.ndarray:
    c = np.array(data.cost, dtype=float)
    c[~data.allowed] = np.inf
    return c


def patch_subtours(data: ArcData, succ) -> np.ndarray | None:
    """Merge the cycles of a successor array into one tour, cheapest exchange first.

    Two cycles are joined by removing an arc a -> a' of one and b -> b' of the other and adding
    a -> b', b -> a' (or, with symmetric costs, a -> b and b' -> a' with the second cycle
    reversed). Returns None if every exchange would use a forbidden (dummy) arc.
    """
    succ = np.array(succ, dtype=np.int64)
    cost = _arc_cost(data)
    while True:
        cyc = cycles_of(succ)
        if len(cyc) == 1:
            return succ
        cyc.sort(key=len)
        small = np.array(cyc[0])
        rest = np.array([v for c in cyc[1:] for v in c])
        a, a2 = small, succ[small]
        b, b2 = rest, succ[rest]
        base = cost[a, a2][:, None] + cost[b, b2][None, :]
        straight = cost[a[:, None], b2[None, :]] + cost[b[None, :], a2[:, None]] - base
        best = np.unravel_index(np.argmin(straight), straight.shape)
        best_val, flip = straight[best], False
        if data.symmetric:
            crossed = cost[a[:, None], b[None, :]] + cost[b2[None, :], a2[:, None]] - base
            if data.dummy is not None and not np.array_equal(data.allowed, data.allowed.T):
                # reversing the dummy's cycle would turn an allowed dummy arc into a forbidden one
                dummy_cycle = next(c for c in cyc if data.dummy in c)
                crossed[:, np.isin(b, dummy_cycle)] = np.inf
            k = np.unravel_index(np.argmin(crossed), crossed.shape)
            if crossed[k] < best_val:
                best, best_val, flip = k, crossed[k], True
        if not np.isfinite(best_val):
            return None
        ai, bi = a[best[0]], b[best[1]]
        ai2, bi2 = succ[ai], succ[bi]
        if not flip:
            succ[ai], succ[bi] = bi2, ai2
        else:
            # a -> b, then b's cycle backwards to b', then b' -> a'
            other = [bi]
            v = int(succ[bi])
            while v != bi:
                other.append(v)
                v = int(succ[v])
            # other = b, b', ..., (pred of b); reversed walk from b: b, pred(b), ..., b'
            order = [bi] + other[:0:-1]
            succ[ai] = bi
            for u, w in zip(order, order[1:]):
                succ[u] = w
            succ[order[-1]] = ai2


def nearest_neighbour(data: ArcData) -> np.ndarray | None:
    """A feasible model cycle by nearest neighbour from the dummy (or node 0), as successors."""
    from solvers.tsp_nearest_neighbour import nearest_walk

    cost = _arc_cost(data)
    n = data.n_nodes
    first = data.dummy if data.dummy is not None else 0
    last = data.end if data.dummy is not None and data.end is not None and data.end != first else None
    order = nearest_walk(n, first, lambda cur, idx: cost[cur, idx], last=last)
    if order is None or not np.isfinite(cost[order[-1], first]):
        return None
    succ = np.empty(n, dtype=np.int64)
    succ[order] = np.roll(order, -1)
    return succ


def cycle_cost(data: ArcData, succ) -> float:
    succ = np.asarray(succ)
    return float(np.sum(data.cost[np.arange(data.n_nodes), succ]))


def start_only(data: ArcData, succ) -> Raw:
    """The answer of an exact solver that ran out of time before its model was built: the
    nearest-neighbour start tour (FEASIBLE, no bound) or nothing."""
    if succ is None:
        return Raw(Status.NO_SOLUTION, stop_reason=StopReason.TIME_LIMIT)
    return Raw(Status.FEASIBLE, solution=tour_from_successors(data, succ), stop_reason=StopReason.TIME_LIMIT,
               extra={"model_built": False})
