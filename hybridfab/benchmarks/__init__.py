"""Solver benchmarks: studies (:mod:`hybridfab.benchmarks.study`: a TOML file, or one stage from
``hybridfab bench STAGE``) run resumably on this machine or a Dask cluster; one run is
:func:`hybridfab.benchmarks.harness.run_one`; ``hybridfab report`` reports the rows.
"""
