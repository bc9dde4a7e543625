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

from formulations.tsp.model_data import ArcData, floor_scaled_costs


@dataclass
class CircuitModel:
    model: object          # ortools.sat.python.cp_model.CpModel
    x: dict                # (i, j) -> literal
    int_cost: np.ndarray   # (N, N) int64, the objective's coefficients
    scale: float           # int_cost = floor(cost * scale)
    data: ArcData


def build_circuit(data: ArcData) -> CircuitModel:
    from ortools.sat.python import cp_model

    int_cost, scale = floor_scaled_costs(data)
    model = cp_model.CpModel()
    x = {(i, j): model.NewBoolVar(f"x_{i}_{j}") for i, j in data.arcs()}
    model.AddCircuit([(i, j, lit) for (i, j), lit in x.items()])
    model.Minimize(sum(int(int_cost[i, j]) * lit for (i, j), lit in x.items() if int_cost[i, j] != 0))
    return CircuitModel(model=model, x=x, int_cost=int_cost, scale=scale, data=data)


def add_tour_hint(m: CircuitModel, succ) -> None:
    """Start CP-SAT from a known tour (successor array over the model's nodes)."""
    for (i, j), lit in m.x.items():
        m.model.AddHint(lit, int(succ[i]) == j)
