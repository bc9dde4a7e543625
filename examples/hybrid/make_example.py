"""Regenerate the hybrid job example's parts (STL), in their own frames (the plan places them).

    PYTHONPATH=. python examples/hybrid/make_example.py

dome.stl  a sphere cap (R 25 mm, 12 mm high) standing on z = 0, centred on the origin
tag.stl   a round tag (R 12 mm, 4 mm high) with a 1 mm chamfer round its top, standing on z = 0

logo.svg is the carving example's logo.
"""

from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).parent


def make_parts() -> None:
    dome = trimesh.creation.icosphere(subdivisions=4, radius=25.0)
    dome = dome.slice_plane([0, 0, 13.0], [0, 0, 1.0], cap=True)
    dome.apply_translation([0.0, 0.0, -13.0])
    dome.export(HERE / "dome.stl")
    # a tag: a cylinder with a 1 mm chamfer on top (a revolved profile; its flat top is one fan)
    profile = np.array([[0, 0], [12, 0], [12, 3], [11, 4], [0, 4]], float)
    tag = trimesh.creation.revolve(profile, sections=64)
    tag.export(HERE / "tag.stl")


if __name__ == "__main__":
    make_parts()
    print("wrote", ", ".join(p.name for p in sorted(HERE.glob("*.stl"))))
