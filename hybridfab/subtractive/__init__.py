"""The subtractive half (thesis chapter 4): an image or SVG carved onto the curved surface of a
printed part with a 5-axis tool.

image -> 2D polylines (:mod:`.image`) -> order (:mod:`.ordering`, TSP stage) -> reachable patch
and its flattening (:mod:`.patch`) -> map back to 3D (:mod:`.projection`) -> tool axis -> IK
(:mod:`.kinematics`) -> 5-axis G-code (:mod:`.gcode`); the job itself is :mod:`.carve`.
"""
