"""Compiled kernels: every ``maacc_mj/_kernels/*.pyx`` becomes ``maacc_mj._kernels.<name>``.

The project's metadata lives in ``pyproject.toml``; this file only declares the extension
modules (setuptools has no declarative form for Cython extensions). Compiler flags are fixed so
that results do not depend on the machine that built the wheel or runs it: no ``-ffast-math``,
no ``-march=native``, and no fused multiply-add contraction (``-ffp-contract=off``), which would
otherwise round differently on CPUs with and without FMA (docs/testing.md, "Pinned results").
"""
from pathlib import Path

from Cython.Build import cythonize
from setuptools import Extension, setup

FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-associative-math"]
DIRECTIVES = {"language_level": 3, "boundscheck": False, "wraparound": False,
              "initializedcheck": False, "cdivision": True, "embedsignature": True}

extensions = [Extension(f"maacc_mj._kernels.{pyx.stem}", [pyx.as_posix()], extra_compile_args=FLAGS)
              for pyx in sorted(Path("maacc_mj/_kernels").glob("*.pyx"))]

setup(ext_modules=cythonize(extensions, compiler_directives=DIRECTIVES, quiet=True))
