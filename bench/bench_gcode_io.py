"""G-code reading and writing speed: the compiled paths against the Python references, on one
file, with their results compared.

Reading: ``parse_gcode(text)`` (plain G0/G1 lines by the compiled reader) against
``parse_gcode(text, fast=False)`` (every line in Python): CPU seconds of each, the ratio, and
whether every column of the move table and every other field is the same. Writing: the file
imported as a plate (``import_gcode``) and written back with ``write_plate``, each path's G1
lines by the compiled writer and by the Python writer (``GCodeEmitter._segments_py``): CPU
seconds, ratio, and whether the two texts are the same byte for byte.

The machine is shared: CPU time (``time.process_time``), the best of ``--repeat`` runs. Files: the
shipped PrusaSlicer pawn, the ``--file`` ones, and the print-farm plate of ``bench_plan.py``
when ``OUT/farm/100_parts/plate.gcode`` is there (1.9 million moves: the size the planner writes
and the verifier reads). Rows go to ``OUT/bench_gcode_io.json``.

    PYTHONPATH=$PWD python bench/bench_gcode_io.py [OUT] [--file FILE.gcode]... [--repeat N] [--no-write]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "tests" / "data" / "gcode" / "prusa_pawn_estimate.gcode"


def _best(fn, repeat: int):
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t)
    return best, out


def measure(path: Path, repeat: int = 2, write: bool = True) -> dict:
    """One file's row (module docstring)."""
    from hybridfab.gcode import _parse_kernel, _write_kernel
    from hybridfab.gcode.parser import parse_gcode, read_gcode_text
    from tests.test_gcode_parser_fast import differences

    _parse_kernel.warm_up()
    _write_kernel.warm_up()
    text = read_gcode_text(path)
    fast_s, fast = _best(lambda: parse_gcode(text), repeat)
    ref_s, ref = _best(lambda: parse_gcode(text, fast=False), 1)
    diff = differences(fast, ref)
    row = {"file": str(path), "lines": len(fast.lines), "rows": len(fast.moves), "parse_cpu_s": fast_s,
           "parse_python_cpu_s": ref_s, "parse_same": not diff}
    print(f"{path.name}: {row['lines']} lines, {row['rows']} rows")
    print(f"  parse: compiled {fast_s:.2f} s CPU, Python {ref_s:.2f} s CPU, {ref_s / max(fast_s, 1e-9):.1f}x; "
          f"same table: {'yes' if not diff else 'NO ' + ', '.join(diff[:3])}")
    if not write:
        return row
    from hybridfab.additive.gcode_import import import_gcode
    from hybridfab.gcode.writer import GCodeEmitter, write_plate
    from hybridfab.machine import load_machine

    plate = import_gcode(fast, name=str(path))
    machine = load_machine("desktop")
    fast_s, out = _best(lambda: write_plate(plate, machine), repeat)
    compiled = GCodeEmitter._segments
    GCodeEmitter._segments = GCodeEmitter._segments_py
    try:
        ref_s, again = _best(lambda: write_plate(plate, machine), 1)
    finally:
        GCodeEmitter._segments = compiled
    row.update(write_cpu_s=fast_s, write_python_cpu_s=ref_s, write_same=out == again)
    print(f"  write (the file imported as a plate, {out.count(chr(10))} lines): compiled {fast_s:.2f} s CPU, "
          f"Python {ref_s:.2f} s CPU, {ref_s / max(fast_s, 1e-9):.1f}x; same text: {'yes' if out == again else 'NO'}")
    return row


def main(out_dir: Path, files: list[Path] | None = None, repeat: int = 2, write: bool = True) -> list[dict]:
    out_dir = Path(out_dir)
    farm = out_dir / "farm" / "100_parts" / "plate.gcode"
    files = [DEFAULT, *(files or []), *([farm] if farm.is_file() else [])]
    rows = [measure(f, repeat, write) for f in files]
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "bench_gcode_io.json").write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    argv = sys.argv[1:]
    files, rest, k = [], [], 0
    repeat = 2
    while k < len(argv):
        if argv[k] == "--file":
            files.append(Path(argv[k + 1]))
            k += 2
        elif argv[k] == "--repeat":
            repeat = int(argv[k + 1])
            k += 2
        else:
            rest.append(argv[k])
            k += 1
    pos = [a for a in rest if not a.startswith("--")]
    main(Path(pos[0]) if pos else ROOT / "out" / "bench", files, repeat, "--no-write" not in rest)
