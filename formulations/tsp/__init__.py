"""TSP stage: tours/paths over points (thesis eq. 3-8..3-14) and ordering of two-ended items."""

from formulations.tsp.problem import ItemOrder, OrderProblem, TourProblem

__all__ = ["ItemOrder", "OrderProblem", "TourProblem"]
