"""Backend status -> :class:`Status`, one table per adapter (see STYLE.md)."""

from __future__ import annotations

from solvers.result import Status


def cpsat_status(code) -> Status:
    from ortools.sat.python import cp_model

    return {
        cp_model.OPTIMAL: Status.OPTIMAL,
        cp_model.FEASIBLE: Status.FEASIBLE,
        cp_model.INFEASIBLE: Status.INFEASIBLE,
        cp_model.UNKNOWN: Status.NO_SOLUTION,
        cp_model.MODEL_INVALID: Status.ERROR,
    }.get(code, Status.ERROR)


def ipopt_status(return_status: str) -> Status:
    """IPOPT on a nonconvex NLP certifies a *local* KKT point, which proves nothing about the
    global optimum: success maps to FEASIBLE (stop reason ``converged``), never OPTIMAL."""
    if return_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        return Status.FEASIBLE
    if return_status in ("Infeasible_Problem_Detected",):
        return Status.INFEASIBLE
    if return_status in ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded",
                         "Maximum_WallTime_Exceeded", "Restoration_Failed",
                         "Search_Direction_Becomes_Too_Small"):
        return Status.FEASIBLE
    return Status.ERROR


def mpsolver_status(code) -> Status:
    """OR-Tools linear solver (pywraplp: SCIP, CP-SAT, GLOP...) result status.

    ``FEASIBLE`` and ``NOT_SOLVED`` come back when a limit (time) stopped the search."""
    from ortools.linear_solver import pywraplp

    S = pywraplp.Solver
    return {
        S.OPTIMAL: Status.OPTIMAL,
        S.FEASIBLE: Status.FEASIBLE,
        S.INFEASIBLE: Status.INFEASIBLE,
        S.NOT_SOLVED: Status.NO_SOLUTION,
        S.UNBOUNDED: Status.ERROR,
        S.ABNORMAL: Status.ERROR,
        S.MODEL_INVALID: Status.ERROR,
    }.get(code, Status.ERROR)


def toppra_status(return_code) -> Status:
    """``TOPPRA.problem_data.return_code`` (a ``ParameterizationReturnCode``)."""
    name = getattr(return_code, "name", str(return_code))
    return {
        "Ok": Status.OPTIMAL,                 # optimal for the discretised path (see the solver)
        "FailUncontrollable": Status.INFEASIBLE,
        "ErrShortPath": Status.ERROR,
        "ErrForwardPassFail": Status.ERROR,
        "ErrUnknown": Status.ERROR,
    }.get(name, Status.ERROR)


def cvxpy_status(status: str) -> Status:
    """``cvxpy.Problem.status`` after ``solve()``."""
    return {
        "optimal": Status.OPTIMAL,
        "optimal_inaccurate": Status.FEASIBLE,
        "infeasible": Status.INFEASIBLE,
        "infeasible_inaccurate": Status.INFEASIBLE,
        "unbounded": Status.ERROR,
        "unbounded_inaccurate": Status.ERROR,
        "user_limit": Status.NO_SOLUTION,
    }.get(status, Status.ERROR)


def routing_status(code, has_solution: bool) -> Status:
    """OR-Tools routing: a solution is FEASIBLE (GLS proves nothing); none is NO_SOLUTION,
    except ROUTING_INVALID (a model error) and ROUTING_INFEASIBLE (proven)."""
    from ortools.constraint_solver import routing_enums_pb2

    st = routing_enums_pb2.RoutingSearchStatus
    if has_solution:
        return Status.FEASIBLE
    if code == st.ROUTING_INVALID:
        return Status.ERROR
    if code == st.ROUTING_INFEASIBLE:
        return Status.INFEASIBLE
    return Status.NO_SOLUTION


def cpsat_parameter_names() -> frozenset:
    """Every field of CP-SAT's ``SatParameters`` (the keys a CP-SAT solver passes through)."""
    import importlib.util

    if importlib.util.find_spec("ortools") is None:
        return frozenset()
    from ortools.sat import sat_parameters_pb2

    return frozenset(f.name for f in sat_parameters_pb2.SatParameters.DESCRIPTOR.fields)
