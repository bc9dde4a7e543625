"""Data prep shared by the exact TSP builders (MTZ, circuit, DFJ).

Every exact model solves a *closed* tour over ``N`` model nodes. An open path, with or without
fixed ends, becomes a closed tour through one extra dummy node ``d = n`` joined to the real
nodes by zero-cost arcs: ``d -> i`` is allowed only for ``i = start`` (any node when the start
is free) and ``i -> d`` only for ``i = end``. Cutting the tour at ``d`` gives the path. A fixed
start of a closed tour only says where the listing begins, so it changes no model.

Costs come from :meth:`TourProblem.dist_matrix`; a callable metric is tabulated there (one
call per ordered pair), which is how the exact models "encode" a callable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formulations.errors import InvalidProblem, Unsupported
from formulations.tsp.problem import TourProblem


@dataclass(frozen=True)
class ArcData:
    """The exact models' view of a :class:`TourProblem`.

    n : int -- nodes of the problem
    n_nodes : int -- nodes of the model (n, or n + 1 with the dummy)
    cost : (N, N) float -- arc costs in the problem's units (0 on dummy arcs and the diagonal)
    allowed : (N, N) bool -- arcs a tour may use (False on the diagonal and on forbidden dummy arcs)
    dummy : int or None -- index of the dummy node (``n``) for open paths
    symmetric : bool -- cost and allowed are symmetric (edge models apply)
    integer : bool -- every cost is an integer
    closed_arcs : int -- arcs of a problem tour that carry cost (n closed, n - 1 open)
    """

    n: int
    n_nodes: int
    cost: np.ndarray
    allowed: np.ndarray
    dummy: int | None
    symmetric: bool
    integer: bool
    closed_arcs: int
    start: int | None
    end: int | None

    def arcs(self) -> list[tuple[int, int]]:
        """Allowed directed arcs (i, j), row-major."""
        i, j = np.nonzero(self.allowed)
        return list(zip(i.tolist(), j.tolist()))

    def edges(self) -> list[tuple[int, int]]:
        """Undirected edges i < j usable in one direction or the other."""
        a = self.allowed | self.allowed.T
        i, j = np.nonzero(np.triu(a, 1))
        return list(zip(i.tolist(), j.tolist()))

    def forced_edges(self) -> list[tuple[int, int]]:
        """Dummy edges an undirected model must fix to 1 (the fixed ends of a path)."""
        if self.dummy is None:
            return []
        return [(min(v, self.dummy), max(v, self.dummy)) for v in (self.start, self.end) if v is not None]


def arc_data(problem: TourProblem, *, max_nodes: int, model: str) -> ArcData:
    """Tabulate the problem's costs for an exact model; refuse what cannot be tabulated."""
    n = problem.n
    if n > max_nodes:
        raise Unsupported(f"the exact model {model!r} is limited to {max_nodes} nodes, this instance has "
                          f"{n}; use a heuristic solver (e.g. two_opt) instead")
    try:
        dist = np.array(problem.dist_matrix(), dtype=float)
    except InvalidProblem as exc:
        raise Unsupported(f"{model}: cannot tabulate the costs ({exc})") from None
    except Exception as exc:  # a callable metric that fails on some pair
        raise Unsupported(f"{model}: the cost callable could not be tabulated: "
                          f"{type(exc).__name__}: {exc}") from None
    if dist.shape != (n, n) or not np.all(np.isfinite(dist[~np.eye(n, dtype=bool)])):
        raise Unsupported(f"{model}: the cost callable gave non-finite or mis-shaped costs")
    if problem.closed:
        cost, allowed, dummy = dist, ~np.eye(n, dtype=bool), None
    else:
        dummy = n
        cost = np.zeros((n + 1, n + 1))
        cost[:n, :n] = dist
        allowed = ~np.eye(n + 1, dtype=bool)
        if problem.start is not None:
            allowed[dummy, :] = False
            allowed[dummy, problem.start] = True
        if problem.end is not None:
            allowed[:, dummy] = False
            allowed[problem.end, dummy] = True
    np.fill_diagonal(cost, 0.0)
    cost.setflags(write=False)
    allowed.setflags(write=False)
    # an undirected model uses edge {d, i} in either direction, so a path with one fixed end
    # is still "symmetric": the orientation is chosen when decoding
    symmetric = bool(np.array_equal(cost, cost.T))
    integer = bool(np.all(cost == np.round(cost)))
    return ArcData(n=n, n_nodes=cost.shape[0], cost=cost, allowed=allowed, dummy=dummy,
                   symmetric=symmetric, integer=integer,
                   closed_arcs=n if problem.closed else n - 1, start=problem.start, end=problem.end)


def floor_scaled_costs(data: ArcData, rel_precision: float = 1e-7,
                       max_coefficient: float = 1e9) -> tuple[np.ndarray, float]:
    """Integer arc costs ``floor(cost * scale)`` for models that need integers (CP-SAT).

    Rounding *down* keeps bounds honest without any slack: every tour's true length is at least
    its scaled length divided by ``scale``, so ``bound_int / scale`` is a valid bound on the true
    optimum. The tour that is optimal for the scaled costs is within ``closed_arcs / scale`` of
    the true optimum; ``scale`` (a power of 10) makes that at most ``rel_precision`` of a cheap
    lower bound on the tour length, capped so that no coefficient exceeds ``max_coefficient``.
    Integer costs are used unscaled (scale 1).
    """
    if data.integer:
        return data.cost.astype(np.int64), 1.0
    real = data.cost[: data.n, : data.n]
    off = ~np.eye(data.n, dtype=bool)
    row_min = np.where(off, real, np.inf).min(axis=1)
    lower = float(row_min.sum() - (row_min.max() if data.dummy is not None else 0.0))
    max_cost = float(real[off].max()) if data.n > 1 else 0.0
    cap = max_coefficient / max_cost if max_cost > 0 else 1.0
    want = data.closed_arcs / (rel_precision * lower) if lower > 0 else cap
    scale = 10.0 ** math.ceil(math.log10(max(min(want, cap), 1.0)))
    if scale > cap:
        scale /= 10.0
    return np.floor(data.cost * scale).astype(np.int64), scale


def tour_from_successors(data: ArcData, succ) -> np.ndarray:
    """A problem tour from a model cycle given as ``succ[i]`` = node after ``i``."""
    succ = np.asarray(succ, dtype=np.int64)
    first = data.dummy if data.dummy is not None else (data.start if data.start is not None else 0)
    cycle = [first]
    for _ in range(data.n_nodes - 1):
        cycle.append(int(succ[cycle[-1]]))
    if data.dummy is not None:
        return np.array(cycle[1:], dtype=np.int64)
    return np.array(cycle, dtype=np.int64)


def successors_from_edges(data: ArcData, edges: list[tuple[int, int]]) -> np.ndarray | None:
    """Orient a Hamiltonian cycle given as undirected edges; None if they are not one cycle.

    With a dummy node, the orientation puts a fixed start right after the dummy (or a fixed end
    right before it).
    """
    nbr: list[list[int]] = [[] for _ in range(data.n_nodes)]
    for i, j in edges:
        nbr[i].append(j)
        nbr[j].append(i)
    if any(len(v) != 2 for v in nbr):
        return None
    first = data.dummy if data.dummy is not None else 0
    nxt = nbr[first][0]
    if data.dummy is not None:
        if data.start is not None:
            nxt = data.start
        elif data.end is not None and nxt == data.end:
            nxt = nbr[first][1]
    succ = np.full(data.n_nodes, -1, dtype=np.int64)
    prev, cur = first, nxt
    succ[first] = nxt
    for _ in range(data.n_nodes - 1):
        a, b = nbr[cur]
        step = b if a == prev else a
        succ[cur] = step
        prev, cur = cur, step
    if cur != first or np.any(succ < 0):
        return None
    return succ


def cycles_of(succ) -> list[list[int]]:
    """The cycles of a successor array (a permutation)."""
    succ = np.asarray(succ, dtype=np.int64)
    seen = np.zeros(succ.size, bool)
    out = []
    for s in range(succ.size):
        if seen[s]:
            continue
        cyc = []
        v = s
        while not seen[v]:
            seen[v] = True
            cyc.append(v)
            v = int(succ[v])
        out.append(cyc)
    return out


class BuildTimeout(Exception):
    """A builder passed its ``deadline`` (a ``time.perf_counter()`` value) before finishing."""


def until(items, deadline: float | None, every: int = 2048):
    """Iterate ``items``, raising :class:`BuildTimeout` once ``deadline`` has passed (checked
    every ``every`` items), so that building a large model honours a solver's time limit."""
    if deadline is None:
        yield from items
        return
    import time

    for k, item in enumerate(items):
        if k % every == 0 and time.perf_counter() > deadline:
            raise BuildTimeout(f"model building passed its deadline after {k} items")
        yield item
