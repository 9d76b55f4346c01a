# The two commands a new user needs:  make demo   and   make test
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: demo test test-fast test-portable lint bench docs install kernels sysdeps clean

$(STAMP): pyproject.toml setup.py $(wildcard maacc_mj/_kernels/*.pyx)
	@echo "==> [1/4] system libraries for off-screen rendering (scripts/sysdeps.sh)"
	@bash scripts/sysdeps.sh
	@echo "==> [2/4] creating $(VENV)/ with $(PY)"
	@$(PY) -m venv $(VENV)
	@echo "==> [3/4] upgrading pip and the build tools (setuptools, Cython: the compiled kernels)"
	@$(VPY) -m pip install -q --upgrade pip "setuptools>=77" "Cython>=3.0"
	@echo "==> [4/4] installing maacc-mj and its dependencies into $(VENV)/ (MuJoCo, NumPy, SciPy, Ray, ..., about a minute)"
	@$(VPY) -m pip install -q -e '.[dev,ray]'
	@touch $(STAMP)
	@echo "==> installed; $(VENV)/bin/maacc-mj is ready"

install: $(STAMP)

## Rebuild the compiled kernels (maacc_mj/_kernels/*.pyx) in place after editing them.
kernels: $(STAMP)
	$(VPY) setup.py -q build_ext --inplace

## Run the main job: the thesis's one-target scenario end to end, with video and figures.
demo: $(STAMP)
	@echo "==> running the thesis's one-target scenario with video and figures into runs/demo/ (about 10 s)"
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VENV)/bin/maacc-mj run scenarios/thesis_one_target_linear.toml --video --out runs/demo

## Run the test suite (lint and type check first).
test: $(STAMP) lint
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VPY) -m pytest -q

## The pinned results again under another OpenBLAS kernel and NumPy's AVX2 loops than this
## machine's own (Haswell, or Prescott where Haswell is the machine's): results must not depend
## on the CPU's floating-point kernels (docs/testing.md, "Pinned results").
test-portable: $(STAMP)
	@own=$$($(VPY) scripts/blas_kernel.py); other=Haswell; [ "$$own" = Haswell ] && other=Prescott; \
	echo "pinned results under OPENBLAS_CORETYPE=$$other (this machine's own: $$own), NumPy without AVX-512"; \
	OPENBLAS_CORETYPE=$$other NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR" \
	  $(VPY) -m pytest -q -p no:cacheprovider tests/test_pinned_results.py

## The tests that need no MuJoCo physics: geometry, learners, schema, plumbing.
test-fast: $(STAMP)
	$(VPY) -m pytest -q -m "not physics and not slow"

## ruff (pyflakes, bugbear, imports, pyupgrade) and mypy.
lint: $(STAMP)
	$(VENV)/bin/ruff check maacc_mj tests benchmarks examples
	$(VENV)/bin/mypy

## Every benchmark under benchmarks/ (figures go to docs/benchmarks.md by hand).
bench: $(STAMP)
	for b in benchmarks/bench_*.py; do PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VPY) $$b || exit 1; done

## Recompute every figure README.md and docs/ publish and rewrite them (scripts/docs_numbers.py, ~3 min).
docs: $(STAMP)
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VPY) scripts/docs_numbers.py

clean:
	rm -rf $(VENV) runs build *.egg-info
