"""Regenerate the carving example: a logo (PNG and SVG) and two curved parts (STL).

    PYTHONPATH=. python examples/carve/make_example.py

dome.stl      a sphere cap (R 40 mm, 25 mm high) standing on the bed at (400, 400)
cylinder.stl  a cylinder (R 30 mm, 80 mm long, axis along X) lying on the bed at (400, 600)
logo.png      "HF" in a ring, 500 x 500 px, black on white
logo.svg      the same idea as vectors (a group transform flips y, as many SVG exporters do)
"""

from pathlib import Path

import cv2
import numpy as np
import trimesh

HERE = Path(__file__).parent


def make_logo_png(path: Path, size: int = 500) -> None:
    img = np.full((size, size), 255, np.uint8)
    c = size // 2
    cv2.circle(img, (c, c), int(size * 0.45), 0, int(size * 0.04))
    cv2.putText(img, "HF", (int(size * 0.2), int(size * 0.63)), cv2.FONT_HERSHEY_SIMPLEX,
                size / 100, 0, int(size * 0.05))
    cv2.imwrite(str(path), img)


SVG = """<svg xmlns="http://www.w3.org/2000/svg" width="60mm" height="60mm" viewBox="0 0 60 60">
  <g transform="translate(0 60) scale(1 -1)">
    <circle cx="30" cy="30" r="27" fill="none" stroke="black"/>
    <path d="M 15 15 L 15 45 M 15 30 L 28 30 M 28 15 L 28 45" fill="none" stroke="black"/>
    <path d="M 34 15 L 34 45 L 46 45 M 34 31 L 43 31" fill="none" stroke="black"/>
    <path d="M 10 8 C 20 2 40 2 50 8" fill="none" stroke="black"/>
  </g>
</svg>
"""


def make_parts() -> None:
    dome = trimesh.creation.icosphere(subdivisions=5, radius=40.0)
    dome = dome.slice_plane([0, 0, 15.0], [0, 0, 1.0], cap=True)
    dome.apply_translation([400.0, 400.0, -15.0])
    dome.export(HERE / "dome.stl")
    cyl = trimesh.creation.cylinder(radius=30.0, height=80.0, sections=180)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    cyl.apply_translation([400.0, 600.0, 30.0])
    cyl.export(HERE / "cylinder.stl")


if __name__ == "__main__":
    make_logo_png(HERE / "logo.png")
    (HERE / "logo.svg").write_text(SVG)
    make_parts()
    print("wrote", ", ".join(p.name for p in sorted(HERE.glob("*.*")) if p.suffix != ".py"))
