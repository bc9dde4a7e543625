"""hybridfab: plan and drive a hybrid additive + subtractive machine.

The domain and the pipeline (meshes, machine, slicing, G-code, carving, DNC, CLI). It builds
formulations from domain data, asks :mod:`solvers` for a solver, and reads the Result.
"""

__version__ = "0.1.0"
