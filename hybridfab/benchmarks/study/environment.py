"""The machine and the library versions a sweep ran with (for the report header)."""

from __future__ import annotations

import os
import platform
from importlib import metadata

#: distributions whose versions the report pins (solver backends first)
PACKAGES = ("ortools", "casadi", "cvxpy", "clarabel", "toppra", "elkai", "numpy", "scipy", "trimesh",
            "numba", "dask", "distributed", "pyarrow", "matplotlib", "hybridfab")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def ipopt_version() -> str | None:
    """IPOPT as shipped inside CasADi (its plugin's version string), when it can be read cheaply."""
    try:
        import casadi
    except ImportError:
        return None
    try:
        return "casadi-bundled" if casadi.has_nlpsol("ipopt") else None
    except Exception:  # an old CasADi without has_nlpsol
        return None


def environment() -> dict:
    import hybridfab

    versions = {p: _version(p) for p in PACKAGES}
    versions["hybridfab"] = versions.get("hybridfab") or hybridfab.__version__
    versions["ipopt"] = ipopt_version()
    return {
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count(), "node": platform.node()},
        "python": platform.python_version(),
        "versions": versions,
    }
