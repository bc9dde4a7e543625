"""``make bench``: run every ``bench/bench_*.py`` (its ``main(out_dir)``) and report the figures.

    python bench/run.py --out out/bench [--only NAME[,NAME...]]

NAME is a benchmark's file name without ``bench_`` and ``.py`` (e.g. ``tsp_exact``). A benchmark
that raises is reported and the others still run; the exit code is then 1.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent


def discover() -> dict[str, Path]:
    return {p.stem.removeprefix("bench_"): p for p in sorted(HERE.glob("bench_*.py"))}


def load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench", help="output folder (default out/bench)")
    parser.add_argument("--only", help="comma-separated benchmark names to run")
    args = parser.parse_args(argv)
    found = discover()
    names = list(found)
    if args.only:
        names = [n.strip().removeprefix("bench_").removesuffix(".py") for n in args.only.split(",") if n.strip()]
        unknown = [n for n in names if n not in found]
        if unknown:
            print(f"bench/run.py: error: unknown benchmark(s) {unknown}; known: {sorted(found)}", file=sys.stderr)
            return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    failed = []
    for name in names:
        print(f"\n=== bench_{name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            load(name, found[name]).main(out)
        except Exception:
            traceback.print_exc()
            failed.append(name)
        print(f"=== bench_{name}: {time.perf_counter() - t0:.1f} s ===", flush=True)
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
        return 1
    print(f"\nresults under {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
