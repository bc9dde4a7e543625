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

from formulations.tsp.model_data import ArcData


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
              directed: bool | None = None) -> DfjModel:
    """Degree constraints and objective; ``integer=False`` gives the LP relaxation (GLOP)."""
    from ortools.linear_solver import pywraplp

    if directed is None:
        directed = not data.symmetric or data.n_nodes < 3
    solver = pywraplp.Solver.CreateSolver(backend)
    if solver is None:
        raise RuntimeError(f"OR-Tools linear solver backend {backend!r} is not available")
    pairs = data.arcs() if directed else data.edges()
    make = solver.BoolVar if integer else (lambda name: solver.NumVar(0.0, 1.0, name))
    x = {(i, j): make(f"x_{i}_{j}") for i, j in pairs}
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
    for (i, j), var in x.items():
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
    inside = set(s)
    terms = [var for (i, j), var in model.x.items() if i in inside and j in inside]
    model.solver.Add(model.solver.Sum(terms) <= len(s) - 1)
    model.cuts.append(tuple(s))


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


def min_cut_sets(n_nodes: int, values: dict, eps: float = 1e-6, tol: float = 1e-4) -> list[list[int]]:
    """Node sets S of a connected fractional support graph whose cut value is below 2 (for
    symmetric models: a violated subtour cut ``x(delta(S)) >= 2``), via a Gomory-Hu tree."""
    import networkx as nx

    g = nx.Graph()
    g.add_nodes_from(range(n_nodes))
    for (i, j), v in values.items():
        if v > eps:
            w = g[i][j]["capacity"] + v if g.has_edge(i, j) else v
            g.add_edge(i, j, capacity=w)
    if not nx.is_connected(g):
        return components(n_nodes, values, eps)
    tree = nx.gomory_hu_tree(g)
    out = []
    for u, v, w in list(tree.edges(data="weight")):
        if w < 2.0 - tol:
            t = tree.copy()
            t.remove_edge(u, v)
            side = nx.node_connected_component(t, u)
            out.append(sorted(side))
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
    terms = [var for (i, j), var in model.x.items() if i in h and j in h]
    terms += [model.x[e] for e in teeth]
    model.solver.Add(model.solver.Sum(terms) <= len(h) + (len(teeth) - 1) // 2)
    model.cuts.append(("blossom", tuple(sorted(h)), tuple(teeth)))


def add_cut(model: DfjModel, cut) -> None:
    """Re-add a cut recorded in another model's ``cuts`` (subtour set or blossom)."""
    if cut and cut[0] == "blossom":
        add_blossom_cut(model, cut[1], cut[2])
    else:
        add_subtour_cut(model, cut)
