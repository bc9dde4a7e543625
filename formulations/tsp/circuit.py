"""CP-SAT TSP model with ``AddCircuit``: one Boolean literal per allowed arc of the model graph
of :mod:`formulations.tsp.model_data` (open paths and fixed ends through the dummy node's
arcs), the circuit constraint, and ``min sum_ij c_ij x_ij`` with integer costs. Builds the
model; does not solve.

CP-SAT needs integer coefficients: TSPLIB metrics and integer matrices are used as they are;
float costs are scaled and rounded *down* (:func:`~formulations.tsp.model_data.floor_scaled_costs`),
so ``bound_int / scale`` is a valid lower bound on the true optimum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.tsp.model_data import ArcData, floor_scaled_costs, until


@dataclass
class CircuitModel:
    model: object          # ortools.sat.python.cp_model.CpModel
    x: dict                # (i, j) -> literal
    int_cost: np.ndarray   # (N, N) int64, the objective's coefficients
    scale: float           # int_cost = floor(cost * scale)
    data: ArcData


def build_circuit(data: ArcData, deadline: float | None = None) -> CircuitModel:
    """The model over ``data``; raises BuildTimeout past ``deadline`` (perf_counter)."""
    from ortools.sat.python import cp_model

    int_cost, scale = floor_scaled_costs(data)
    model = cp_model.CpModel()
    x = {(i, j): model.NewBoolVar(f"x_{i}_{j}") for i, j in until(data.arcs(), deadline)}
    model.AddCircuit([(i, j, lit) for (i, j), lit in x.items()])
    weighted = [(lit, int(int_cost[i, j])) for (i, j), lit in x.items() if int_cost[i, j] != 0]
    model.Minimize(cp_model.LinearExpr.WeightedSum([v for v, _ in weighted], [c for _, c in weighted]))
    return CircuitModel(model=model, x=x, int_cost=int_cost, scale=scale, data=data)


def add_tour_hint(m: CircuitModel, succ) -> None:
    """Start CP-SAT from a known tour (successor array over the model's nodes)."""
    for (i, j), lit in m.x.items():
        m.model.AddHint(lit, int(succ[i]) == j)
