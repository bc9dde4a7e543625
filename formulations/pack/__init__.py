"""Pack stage: rectangles on the bed, no overlap (eq. 3-4, 3-5), minimising a tour or any cost."""

from formulations.pack.costs import METRIC_NAMES, TourCost, TransitionTime, metric_matrix, tour_lower_bound
from formulations.pack.problem import PackProblem

__all__ = ["METRIC_NAMES", "PackProblem", "TourCost", "TransitionTime", "metric_matrix",
           "tour_lower_bound"]
