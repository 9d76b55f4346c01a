"""Compiled kernels (Cython, built with the package by ``setup.py``).

Each module here has a pure-NumPy reference implementation elsewhere in the package, which
the tests compare it with; the kernels change how the arithmetic is scheduled, not what is
computed (docs/benchmarks.md says what each one replaced and what it measured).
"""
