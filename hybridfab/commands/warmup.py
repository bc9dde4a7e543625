"""``hybridfab warmup``: compile the numba kernels into their on-disk cache now.

numba compiles a kernel on its first call in a fresh cache, which costs about 20 s of CPU for
the TSP local search alone: a user who asks for a 2-second solve would wait that long once.
``make`` runs this right after installing, so the first real command loads compiled kernels
from the cache. Each step runs the kernels on a toy input with the argument types of real
calls (numba compiles one version per signature).
"""

from __future__ import annotations

import sys
import time

_TOY_GCODE = """G90
M83
G1 Z0.2 F600
G1 X10 Y10 F6000
G1 X20 Y10 E0.5 F1200
G1 X20 Y20 E0.5
G0 X0 Y0
"""

# two square layers of a labelled part with a line sticking out (an overhang on the second), a
# third layer far above (nothing below it to look at), then travels down through it (every
# collision kernel)
_TOY_PLATE = "\n".join(
    ["G90", "M83", "; printing object toy"]
    + [f";HEIGHT:0.2\nG1 Z{z} F600\nG1 X10 Y10 F6000\nG1 X20 Y10 E0.5 F1200\nG1 X20 Y20 E0.5\nG1 X10 Y20 E0.5\n"
       f"G1 X10 Y10.2 E0.5\nG1 X19.8 Y19.8 E0.5\nG1 X{20 + 25 * z:g} Y19.8 E0.5" for z in (0.2, 0.4, 25.0)]
    + ["; stop printing object toy", "G1 Z0.5 F600", "G1 X30 Y30 F6000", "G1 X0 Y0", ""])


def register(sub) -> None:
    p = sub.add_parser("warmup", help="compile the numba kernels into their cache (make runs it)",
                       description="Compile every numba kernel now (or load it from numba's disk "
                                   "cache), so that the first real command does not pay the "
                                   "compilation time. make runs this after installing.")
    p.set_defaults(func=run)


def steps():
    """(name, callable) for every group of compiled kernels."""

    def tsp_fast():
        from formulations.tsp.fast import warm_up
        warm_up()

    def tsp_local_search():
        from solvers._tsp_graph import warm_up
        warm_up()

    def gcode_planner():
        from hybridfab.gcode.estimate import estimate_parsed
        from hybridfab.gcode.parser import parse_gcode
        estimate_parsed(parse_gcode(_TOY_GCODE))

    def gcode_reader():
        from hybridfab.gcode._parse_kernel import warm_up
        warm_up()

    def gcode_writer():
        from hybridfab.gcode._write_kernel import warm_up
        warm_up()

    def orient_support():
        import trimesh

        from hybridfab.additive.orient import orient_part
        from hybridfab.config.job import OrientSection

        orient_part(trimesh.creation.icosphere(subdivisions=1, radius=10.0), "auto", OrientSection())

    def verifier():
        import numpy as np

        from hybridfab.gcode.parser import parse_gcode
        from hybridfab.gcode.verify import PartFootprint, Verifier
        from hybridfab.machine import load_machine

        square = np.array([(10.0, 10.0), (20.0, 10.0), (20.0, 20.0), (10.0, 20.0)])
        Verifier(load_machine("desktop")).verify(parse_gcode(_TOY_PLATE), [PartFootprint("toy", square)])

    return [("TSP evaluator (Held-Karp, nearest neighbour, 2-opt)", tsp_fast),
            ("TSP local search (2-opt, Or-opt, kicks)", tsp_local_search),
            ("G-code reader (plain G0/G1 lines)", gcode_reader),
            ("G-code writer (a path's G1 lines)", gcode_writer),
            ("G-code motion planner", gcode_planner),
            ("orientation support estimate (landing search, bed contact)", orient_support),
            ("G-code verifier (height map, head boxes, overhang support)", verifier)]


def run(args) -> int:
    for name, step in steps():
        t0 = time.perf_counter()
        step()
        print(f"compiled {name} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0
