"""Dantzig-Fulkerson-Johnson TSP model (degree constraints + subtour elimination), OR-Tools
linear solver (pywraplp). Builds the model and its cuts; does not solve.

Symmetric costs use one variable per edge ``x_e`` (thesis eq. 3-8 with x_ij = x_ji):

    min  sum_e c_e x_e
    s.t. sum_{e in delta(i)} x_e = 2                 for every node i
         sum_{e in E(S)} x_e <= |S| - 1              for subsets S (added lazily)
         x_e in {0, 1}

Asymmetric costs use arcs ``x_ij`` with in- and out-degree 1 and the directed subtour cut
``sum_{i, j in S} x_ij <= |S| - 1``. Open paths and fixed ends go through the dummy node of
:mod:`formulations.tsp.model_data`. The subtour cuts are exponentially many, so the solver adds
only those violated by the current solution (:func:`components`, :func:`min_cut_sets`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formulations.tsp.model_data import ArcData, until


@dataclass
class DfjModel:
    """A built DFJ model: the pywraplp solver object and its variables by edge or arc."""

    solver: object                 # ortools.linear_solver.pywraplp.Solver
    x: dict                        # (i, j) -> variable; i < j when not directed
    directed: bool
    data: ArcData
    cuts: list = field(default_factory=list)  # node sets cut so far

    def values(self) -> dict:
        return {k: v.solution_value() for k, v in self.x.items()}


def build_dfj(data: ArcData, *, backend: str = "SCIP", integer: bool = True,
              directed: bool | None = None, deadline: float | None = None) -> DfjModel:
    """Degree constraints and objective; ``integer=False`` gives the LP relaxation (GLOP).
    Raises BuildTimeout past ``deadline`` (a perf_counter value)."""
    from ortools.linear_solver import pywraplp

    if directed is None:
        directed = not data.symmetric or data.n_nodes < 3
    solver = pywraplp.Solver.CreateSolver(backend)
    if solver is None:
        raise RuntimeError(f"OR-Tools linear solver backend {backend!r} is not available")
    pairs = data.arcs() if directed else data.edges()
    make = solver.BoolVar if integer else (lambda name: solver.NumVar(0.0, 1.0, name))
    x = {(i, j): make(f"x_{i}_{j}") for i, j in until(pairs, deadline)}
    if directed:
        out_arcs: list[list] = [[] for _ in range(data.n_nodes)]
        in_arcs: list[list] = [[] for _ in range(data.n_nodes)]
        for (i, j), var in x.items():
            out_arcs[i].append(var)
            in_arcs[j].append(var)
        for v in range(data.n_nodes):
            solver.Add(solver.Sum(out_arcs[v]) == 1)
            solver.Add(solver.Sum(in_arcs[v]) == 1)
    else:
        incident: list[list] = [[] for _ in range(data.n_nodes)]
        for (i, j), var in x.items():
            incident[i].append(var)
            incident[j].append(var)
        for v in range(data.n_nodes):
            solver.Add(solver.Sum(incident[v]) == 2)
        for e in data.forced_edges():
            x[e].SetLb(1.0)
    obj = solver.Objective()
    for (i, j), var in until(x.items(), deadline):
        obj.SetCoefficient(var, float(data.cost[i, j]))
    obj.SetMinimization()
    return DfjModel(solver=solver, x=x, directed=directed, data=data)


def add_subtour_cut(model: DfjModel, nodes) -> None:
    """``sum_{inside S} x <= |S| - 1``, written on the smaller side of the cut (same cut,
    fewer terms: for a symmetric model E(S) and E(V minus S) give equivalent cuts)."""
    s = sorted(set(int(v) for v in nodes))
    n = model.data.n_nodes
    if not 2 <= len(s) <= n - 1:
        return
    if not model.directed and len(s) > n // 2:
        s = sorted(set(range(n)) - set(s))
        if len(s) < 2:
            return
    _add_le(model, _inner_terms(model, s), len(s) - 1)
    model.cuts.append(tuple(s))


def _add_le(model: DfjModel, variables: list, rhs: float) -> None:
    """``sum(variables) <= rhs`` through the coefficient API (faster than building a Sum)."""
    ct = model.solver.Constraint(-model.solver.infinity(), float(rhs))
    for var in variables:
        ct.SetCoefficient(var, 1.0)


def _inner_terms(model: DfjModel, nodes: list[int]) -> list:
    """Variables of the edges (arcs) with both ends in ``nodes``, by pairs: O(|S|^2), not O(E)."""
    x = model.x
    out = []
    for a, i in enumerate(nodes):
        for j in nodes[a + 1:]:
            for key in ((i, j), (j, i)) if model.directed else ((min(i, j), max(i, j)),):
                var = x.get(key)
                if var is not None:
                    out.append(var)
    return out


def components(n_nodes: int, values: dict, eps: float = 1e-6) -> list[list[int]]:
    """Connected components of the support graph {e : x_e > eps} (edges or arcs, as undirected)."""
    parent = list(range(n_nodes))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for (i, j), v in values.items():
        if v > eps:
            ri, rj = find(i), find(j)
            if ri != rj:
                parent[ri] = rj
    groups: dict[int, list[int]] = {}
    for v in range(n_nodes):
        groups.setdefault(find(v), []).append(v)
    return list(groups.values())


def min_cut_sets(n_nodes: int, values: dict, eps: float = 1e-6, tol: float = 1e-4,
                 deadline: float | None = None) -> list[list[int]]:
    """Node sets S of a connected fractional support graph whose cut value is below 2 (for
    symmetric models: a violated subtour cut ``x(delta(S)) >= 2``).

    Gusfield's Gomory-Hu tree: n - 1 maximum flows (scipy, capacities scaled to integers),
    each giving the minimum cut between a node and its current tree parent. Stops early at
    ``deadline`` (a ``time.perf_counter()`` value) with the cuts found so far.
    """
    import time

    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order, maximum_flow

    keys = [k for k, v in values.items() if v > eps]
    if not keys:
        return []
    if len(components(n_nodes, {k: 1.0 for k in keys})) > 1:
        return components(n_nodes, values, eps)
    scale = 1e6
    i = np.array([a for a, _ in keys])
    j = np.array([b for _, b in keys])
    cap = np.rint(np.array([values[k] for k in keys]) * scale).astype(np.int32)
    graph = sp.csr_matrix((np.r_[cap, cap], (np.r_[i, j], np.r_[j, i])), shape=(n_nodes, n_nodes))
    graph.sum_duplicates()
    parent = np.zeros(n_nodes, dtype=np.int64)
    seen, out = set(), []
    for s in range(1, n_nodes):
        if deadline is not None and time.perf_counter() > deadline:
            break
        t = int(parent[s])
        res = maximum_flow(graph, s, t)
        residual = (graph - res.flow).tocsr()
        residual.data[residual.data < 0] = 0
        residual.eliminate_zeros()
        side = np.zeros(n_nodes, bool)
        side[breadth_first_order(residual, s, directed=True, return_predecessors=False)] = True
        later = np.arange(n_nodes) > s
        parent[later & side & (parent == t)] = s
        if res.flow_value / scale < 2.0 - tol:
            cut = frozenset(np.flatnonzero(side if not side[0] else ~side).tolist())
            if cut not in seen:
                seen.add(cut)
                out.append(sorted(cut))
    return out


def integer_edges(model: DfjModel) -> list[tuple[int, int]]:
    """Edges (or arcs) whose variable is 1 in the current solution."""
    return [k for k, v in model.values().items() if v > 0.5]



def blossoms(n_nodes: int, values: dict, eps: float = 1e-6) -> list[tuple[list[int], list[tuple[int, int]]]]:
    """Violated 2-matching (blossom) inequalities of a fractional solution, by the classic
    heuristic: each connected component H of the fractional edges (eps < x_e < 1 - eps) whose
    edges at 1 leaving H (the teeth T) are odd in number (>= 3) and pairwise disjoint gives
    ``x(E(H)) + x(T) <= |H| + (|T| - 1) / 2``, violated by 1/2. Valid for every tour (each is a
    2-matching); symmetric models only. Returns (handle, teeth) pairs."""
    frac = {k: v for k, v in values.items() if eps < v < 1 - eps}
    ones = [k for k, v in values.items() if v >= 1 - eps]
    out = []
    touched = {v for e in frac for v in e}
    for comp in components(n_nodes, frac, eps):
        if len(comp) < 3 or comp[0] not in touched:
            continue
        h = set(comp)
        teeth = [e for e in ones if (e[0] in h) != (e[1] in h)]
        ends = [v for e in teeth for v in e]
        if len(teeth) >= 3 and len(teeth) % 2 == 1 and len(set(ends)) == len(ends):
            out.append((sorted(h), teeth))
    return out


def add_blossom_cut(model: DfjModel, handle, teeth) -> None:
    """``x(E(H)) + sum_{e in T} x_e <= |H| + (|T| - 1) / 2`` (see :func:`blossoms`)."""
    h = set(handle)
    terms = _inner_terms(model, sorted(h)) + [model.x[e] for e in teeth]
    _add_le(model, terms, len(h) + (len(teeth) - 1) // 2)
    model.cuts.append(("blossom", tuple(sorted(h)), tuple(teeth)))


def add_cut(model: DfjModel, cut) -> None:
    """Re-add a cut recorded in another model's ``cuts`` (subtour set or blossom)."""
    if cut and cut[0] == "blossom":
        add_blossom_cut(model, cut[1], cut[2])
    else:
        add_subtour_cut(model, cut)
