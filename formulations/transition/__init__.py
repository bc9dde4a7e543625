"""The transition stage: retract, lift, travel, lower, unretract in minimum time (thesis §3.5).

>>> from formulations.transition import TransitionProblem, transition_waypoints, stop_time_batch
"""

from formulations.transition.path import LineArcPath, graded_grid, split_pieces
from formulations.transition.problem import TransitionProblem, transition_waypoints
from formulations.transition.profiles import (
    closed_form_time,
    lift_travel_time_batch,
    rest_to_rest_time,
    retract_time,
    segment_limits,
    stop_time_batch,
)
from formulations.transition.rounded import Piece, rounded_pieces
from formulations.transition.timed import TimedPath

__all__ = [
    "LineArcPath", "Piece", "TimedPath", "TransitionProblem", "closed_form_time", "graded_grid",
    "lift_travel_time_batch", "rest_to_rest_time", "retract_time", "rounded_pieces",
    "segment_limits", "split_pieces", "stop_time_batch", "transition_waypoints",
]
