"""Solver benchmarks: study files, instance generators, resumable sweeps, executors, reports.

>>> from hybridfab.benchmarks.sweep import run_study
>>> run_study("examples/bench/smoke.toml", "out/smoke")          # results.jsonl + study.json
"""
