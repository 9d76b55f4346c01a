# The two commands a new user needs:  make demo   and   make test
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: demo test test-fast lint bench docs install sysdeps clean

$(STAMP): pyproject.toml
	@bash scripts/sysdeps.sh
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[dev,ray]'
	@touch $(STAMP)

install: $(STAMP)

## Run the main job: the thesis's one-target scenario end to end, with video and figures.
demo: $(STAMP)
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VENV)/bin/maacc-mj run scenarios/thesis_one_target_linear.toml --video --out runs/demo

## Run the test suite (lint and type check first).
test: $(STAMP) lint
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VPY) -m pytest -q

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
