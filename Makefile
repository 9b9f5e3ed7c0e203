# repro: every target depends on `setup`, so a first command on a fresh machine works from nothing.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3
LOCK := requirements.lock
# The environment lives outside the clone, keyed by the lock file and the Python version, so CI and
# repeated `make setup` reuse it. `.venv` in the clone is a link to it.
VENV_ROOT ?= $(HOME)/.cache/repro/venvs
VENV_KEY := $(shell (cat $(LOCK); $(PYTHON) -c 'import sys; print(sys.version)') | sha256sum | cut -c1-16)
VENV := $(VENV_ROOT)/$(VENV_KEY)
BIN := .venv/bin
REPRO := $(BIN)/repro

# Offscreen rendering on machines without a display (MuJoCo).
export MUJOCO_GL ?= egl
# A local copy of MuJoCo Menagerie beside the clone (offline machines); elsewhere the
# mujoco-menagerie package downloads the Panda model on first use.
ifneq ($(wildcard ../shared/menagerie/franka_emika_panda),)
export MENAGERIE_ROOT ?= $(abspath ../shared/menagerie)
endif

.PHONY: help setup data cache test lint smoke bench figures mlflow-ui reproduce-table1 lock clean-venv

PROFILE ?= auto  # auto: paper where CUDA is present, cpu otherwise

help:  ## list the targets
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-18s %s\n", $$1, $$2}'

setup:  ## create the pinned environment (idempotent; reused across clones)
	@set -e; \
	if [ ! -f $(VENV)/.complete ]; then \
	  echo "[setup] creating $(VENV) from $(LOCK)"; rm -rf $(VENV); mkdir -p $(VENV_ROOT); \
	  $(PYTHON) -m venv $(VENV); $(VENV)/bin/pip install -q --upgrade pip; \
	  $(VENV)/bin/pip install -q -r $(LOCK); touch $(VENV)/.complete; fi; \
	ln -sfn $(VENV) .venv; \
	src="$(CURDIR) $$(sha256sum pyproject.toml | cut -c1-16)"; \
	if [ "$$(cat $(VENV)/.repro-src 2>/dev/null)" != "$$src" ] || [ ! -x $(REPRO) ]; then \
	  $(VENV)/bin/pip install -q --no-deps --no-build-isolation -e . ; echo "$$src" > $(VENV)/.repro-src; fi

lock:  ## rewrite requirements.lock from the current environment
	@{ head -2 $(LOCK); $(BIN)/pip freeze --all --exclude-editable | grep -vE "^(repro|pip|wheel)=="; } > $(LOCK).new && mv $(LOCK).new $(LOCK)

clean-venv:  ## remove this clone's environment
	rm -rf $(VENV) .venv

data: setup  ## simulate the paper's dataset (1188 sequences, 640x480) into runs/data/sim
	$(REPRO) simulate

cache: setup  ## build the training cache of the simulated dataset (PROFILE=auto|cpu|paper|smoke)
	$(REPRO) cache profile=$(PROFILE)

test: setup  ## run the test suite (includes the slow end-to-end tests; deselect with PYTEST_ARGS="-m 'not slow'")
	$(BIN)/pytest -q $(PYTEST_ARGS)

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

figures: setup  ## every figure and Table 2 of the paper from the tracked runs (PROFILE=auto|cpu|paper) -> paper_figures/
	$(REPRO) figures profile=$(PROFILE)

mlflow-ui: setup  ## browse the runs: MLflow UI on http://127.0.0.1:5000
	$(REPRO) mlflow-ui

reproduce-table1: setup  ## the main job: data, the Table 1 grid (PROFILE=auto|cpu|paper), Table 1 in paper_figures/
	$(REPRO) simulate
	$(REPRO) check-data
	$(REPRO) grid profile=$(PROFILE)
	$(REPRO) table profile=$(PROFILE)
