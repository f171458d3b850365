"""Benchmarks, outside the library's estimators: ``python -m planecal.bench``.

:mod:`~planecal.simulate.instances` makes the random instances with known truth that the
benchmark and the tests use; :mod:`~planecal.bench.run` times the solvers and estimators.
"""
