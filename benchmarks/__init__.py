"""The benchmark scripts (each run as ``python benchmarks/NAME.py ...``, see
docs/benchmarks.md) and the code they share, importable as ``benchmarks.NAME`` from the
repository root (pytest puts it on the path: ``pythonpath`` in pyproject.toml).

Shared modules, not scripts: :mod:`benchmarks.detector_error` (what a detector's 2D error
costs FLEX: sim_agreement.py, error_anatomy.py).
"""
