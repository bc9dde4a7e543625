"""Miller-Tucker-Zemlin TSP integer program (thesis eq. 3-8..3-14), OR-Tools linear solver API
(pywraplp). Builds the model; does not solve.

Over the ``N`` nodes of the model graph (:mod:`formulations.tsp.model_data`), with node ``r``
the root (the dummy node of an open path, else node 0):

    min  sum_ij c_ij x_ij                                  (3-8)
    s.t. sum_j x_ij = 1                  for every i        (3-9)  leave each node once
         sum_i x_ij = 1                  for every j        (3-10) enter each node once
         u_i - u_j + N x_ij <= N - 1     for i, j != r      (3-11) order: no subtour avoids r
         1 <= u_i <= N - 1               for i != r         (3-12)
         x_ij in {0, 1}, u_i integer                        (3-13, 3-14)

The root has no order variable: fixing it is what lets (3-11) forbid exactly the subtours
that miss it. MTZ is compact but weak -- its LP relaxation is typically 10-20 % below the
optimum -- which is why :mod:`formulations.tsp.dfj` exists.

Backends: SCIP takes the float costs as they are; CP-SAT needs integers, so it gets
``floor(cost * scale)`` (:func:`~formulations.tsp.model_data.floor_scaled_costs`; bounds
divided by ``scale`` stay valid).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.tsp.model_data import ArcData, floor_scaled_costs, until

#: option value -> pywraplp solver id
BACKENDS = {"scip": "SCIP", "cp-sat": "CP_SAT"}


@dataclass
class MtzModel:
    solver: object       # ortools.linear_solver.pywraplp.Solver
    x: dict              # (i, j) -> Boolean variable
    u: dict              # node -> order variable (every node but the root)
    root: int
    scale: float         # objective coefficients = cost * scale (floored for CP-SAT), 1 for SCIP
    data: ArcData


def build_mtz(data: ArcData, backend: str = "scip", deadline: float | None = None) -> MtzModel:
    """The model over ``data``; raises BuildTimeout past ``deadline`` (perf_counter)."""
    from ortools.linear_solver import pywraplp

    solver = pywraplp.Solver.CreateSolver(BACKENDS[backend])
    if solver is None:
        raise RuntimeError(f"OR-Tools linear solver backend {backend!r} is not available")
    if backend == "cp-sat":
        cost, scale = floor_scaled_costs(data)
    else:
        cost, scale = np.asarray(data.cost, dtype=float), 1.0
    big_n = data.n_nodes
    root = data.dummy if data.dummy is not None else 0
    # variables
    x = {(i, j): solver.BoolVar(f"x_{i}_{j}") for i, j in until(data.arcs(), deadline)}
    u = {i: solver.IntVar(1, big_n - 1, f"u_{i}") for i in range(big_n) if i != root}
    # constraints
    out_arcs: list[list] = [[] for _ in range(big_n)]
    in_arcs: list[list] = [[] for _ in range(big_n)]
    for (i, j), var in x.items():
        out_arcs[i].append(var)
        in_arcs[j].append(var)
    for v in range(big_n):
        solver.Add(solver.Sum(out_arcs[v]) == 1)   # (3-9)
        solver.Add(solver.Sum(in_arcs[v]) == 1)    # (3-10)
    for (i, j), var in until(x.items(), deadline):
        if i != root and j != root:
            solver.Add(u[i] - u[j] + big_n * var <= big_n - 1)  # (3-11)
    # objective
    obj = solver.Objective()
    for (i, j), var in x.items():
        obj.SetCoefficient(var, float(cost[i, j]))
    obj.SetMinimization()
    return MtzModel(solver=solver, x=x, u=u, root=root, scale=scale, data=data)
