# repro: every target depends on `setup`, so a first command on a fresh machine works from nothing.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3
LOCK := requirements.lock
# Two environments. The heavy one (torch, MuJoCo, MLflow, ... pinned by the lock file) lives outside the clone,
# keyed by the lock file and the Python version, and is shared by every clone and by CI's repeated `make setup`;
# this package is never installed into it. Each clone has its own thin `.venv`: its site-packages holds links to
# the shared packages, its scripts (pytest, ruff, mlflow, ...) run its own interpreter, and this clone is
# installed into it in editable mode, so `.venv/bin/repro` always runs this clone's code and writes its runs/.
VENV_ROOT ?= $(HOME)/.cache/repro/venvs
VENV_KEY := $(shell (cat $(LOCK); $(PYTHON) -c 'import sys; print(sys.version)') | sha256sum | cut -c1-16)
VENV := $(VENV_ROOT)/$(VENV_KEY)
BIN := .venv/bin
REPRO := $(BIN)/repro

# Offscreen rendering on machines without a display (MuJoCo).
export MUJOCO_GL ?= egl
# The Panda model: MENAGERIE_ROOT, else the Menagerie copy beside the clone, else a download; the rule is
# repro.config.menagerie_root, which every command applies itself.

.PHONY: help setup venv-path data cache test test-fast lint smoke bench gpu-check figures mlflow-ui reproduce-table1 lock clean-venv

PROFILE ?= auto  # auto: paper where CUDA is present, cpu otherwise

help:  ## list the targets
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-18s %s\n", $$1, $$2}'

setup:  ## create the pinned environment (shared across clones, once) and this clone's thin .venv over it
	@set -e; \
	if [ ! -f $(VENV)/.complete ]; then \
	  echo "[setup] creating $(VENV) from $(LOCK)"; rm -rf $(VENV); mkdir -p $(VENV_ROOT); \
	  $(PYTHON) -m venv $(VENV); $(VENV)/bin/pip install -q --upgrade pip; \
	  $(VENV)/bin/pip install -q -r $(LOCK); touch $(VENV)/.complete; fi; \
	want="links-v1 $(VENV) $(CURDIR) $$(sha256sum pyproject.toml | cut -c1-16)"; \
	if [ -L .venv ] || [ "$$(cat .venv/.repro-clone 2>/dev/null)" != "$$want" ] || [ ! -x $(REPRO) ]; then \
	  echo "[setup] .venv: this clone's own environment over $(VENV)"; \
	  rm -rf .venv; $(PYTHON) -m venv --without-pip .venv; \
	  shared=$$($(VENV)/bin/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))'); \
	  own=$$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))'); \
	  for e in "$$shared"/*; do n=$${e##*/}; \
	    case $$n in __editable__*|repro-*.dist-info|__pycache__) continue;; esac; ln -s "$$e" "$$own/$$n"; done; \
	  for f in $(VENV)/bin/*; do n=$${f##*/}; \
	    case $$n in python*|pip*|activate*|Activate*|repro) continue;; esac; \
	    if head -n 1 "$$f" | grep -q "^#!$(VENV)/bin/python"; then \
	      { echo "#!$(CURDIR)/.venv/bin/python"; tail -n +2 "$$f"; } > .venv/bin/$$n; chmod +x .venv/bin/$$n; \
	    else ln -sfn "$$f" .venv/bin/$$n; fi; done; \
	  .venv/bin/python -m pip install -q --no-deps --no-build-isolation --disable-pip-version-check -e . \
	    > .venv/pip-install.log 2>&1 || { cat .venv/pip-install.log >&2; exit 1; }; \
	  if [ ! -x $(REPRO) ]; then echo "[setup] could not install this clone into .venv" >&2; exit 1; fi; \
	  echo "$$want" > .venv/.repro-clone; fi

venv-path:  ## print the shared environment's folder (the lock file's hash)
	@echo $(VENV)

lock:  ## rewrite requirements.lock from the current environment
	@{ head -2 $(LOCK); $(VENV)/bin/pip freeze --all --exclude-editable | grep -vE "^(repro|pip|wheel)=="; } > $(LOCK).new && mv $(LOCK).new $(LOCK)

clean-venv:  ## remove this clone's .venv (the shared environment in $(VENV_ROOT) stays for the other clones)
	rm -rf .venv

data: setup  ## simulate the paper's dataset (1188 sequences, 640x480) into runs/data/sim-$(CONDITIONS) (CONDITIONS=as_recorded|shuffled|fixed)
	$(REPRO) simulate dataset.conditions=$(CONDITIONS)

cache: setup  ## build the training cache of the simulated dataset (PROFILE=auto|cpu|paper|smoke)
	$(REPRO) cache profile=$(PROFILE)

test: setup  ## run the test suite (includes the slow end-to-end tests; deselect with PYTEST_ARGS="-m 'not slow'")
	$(BIN)/pytest -q $(PYTEST_ARGS)

test-fast: setup  ## the fast tier: every test not marked slow, and none of them trains (a test that does fails: tests/fast_tier/)
	REPRO_FAST_TIER=1 $(BIN)/pytest -q -m "not slow" $(PYTEST_ARGS)

lint: setup  ## ruff format check and lint
	$(BIN)/ruff check repro tests
	$(BIN)/ruff format --check repro tests

smoke: setup  ## CI smoke: the whole path on a tiny simulated set (grid of E3, V1 for 2 epochs, rerun skips, table)
	$(REPRO) simulate dataset=tiny
	$(REPRO) grid profile=smoke
	$(REPRO) grid profile=smoke
	$(REPRO) table profile=smoke

bench: setup  ## training throughput: package step vs reference-style step, one epoch (cpu profile)
	$(REPRO) simulate
	$(REPRO) bench experiment=E3 profile=cpu

# The paper profile on a GPU before its grid: exits 2 at once (before simulating) where there is no CUDA.
EPOCHS ?= 3
gpu-check: setup  ## on a GPU: E3 and V1 of the paper profile for EPOCHS=3 epochs; step time, throughput, peak memory, precision, the 144-run estimate -> runs/gpu-check/
	$(BIN)/python -m repro.grid.gpu_check --probe
	$(REPRO) simulate
	$(BIN)/python -m repro.grid.gpu_check --epochs $(EPOCHS)

figures: setup  ## every figure and Table 2 of the paper, claims.md, from the tracked runs (PROFILE=auto|cpu|paper, CONDITIONS=...) -> paper_figures/
	$(REPRO) figures profile=$(PROFILE) dataset.conditions=$(CONDITIONS)

mlflow-ui: setup  ## browse the runs: MLflow UI on 127.0.0.1:5000, prints the URL of the profile's runs table with Table 1's columns (PROFILE=...)
	$(REPRO) mlflow-ui profile=$(PROFILE)

# The simulated lab's conditions (docs/simulation.md): as_recorded (the default), shuffled (the de-confounded
# control) or fixed. `make reproduce-table1 CONDITIONS=shuffled` runs the control into the same MLflow store:
# the condition is a tag and part of every run key, and `repro table` shows the conditions side by side.
CONDITIONS ?= as_recorded

reproduce-table1: setup  ## the main job: data, the Table 1 grid (PROFILE=auto|cpu|paper, CONDITIONS=as_recorded|shuffled|fixed), Table 1 in paper_figures/
	$(REPRO) simulate dataset.conditions=$(CONDITIONS)
	$(REPRO) check-data dataset.conditions=$(CONDITIONS)
	$(REPRO) grid profile=$(PROFILE) dataset.conditions=$(CONDITIONS)
	$(REPRO) table profile=$(PROFILE) dataset.conditions=$(CONDITIONS)
