# pt1300_dynamics: `make run` starts the node, `make test` runs every test. Both set up .venv from
# nothing first (idempotent: stamps under .venv/.stamps skip what is already installed).
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip install --quiet -c requirements/constraints.txt
STAMPS := $(VENV)/.stamps
# mk/*.mk add their own set-up stamps to SETUP
SETUP := $(STAMPS)/core $(STAMPS)/validate

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMPS)/core: requirements/core.txt requirements/constraints.txt setup.py | $(PY)
	$(PIP) -r requirements/core.txt
	$(PIP) --no-deps -e .
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/validate: requirements/validate.txt requirements/constraints.txt | $(PY)
	$(PIP) -r requirements/validate.txt
	@mkdir -p $(STAMPS) && touch $@

include $(wildcard mk/*.mk)

.PHONY: help setup test lint format demo bench clean
# Every target a user calls carries a `## what it does` after its prerequisites: that is this list.
help: ## this list of targets
	@awk -F ':[^#]*## ' '/^[a-zA-Z0-9_-]+:[^#]*## / {printf "make %-18s %s\n", $$1, $$2}' \
		$(MAKEFILE_LIST)

setup: $(SETUP) ## create .venv and install everything the tests need (idempotent)

# The tests build this repository in a temporary workspace themselves, as a user does; the venv
# is their ROS underlay (ROS_UNDERLAY, mk/ros.mk).
test: setup ## set up and run the whole test suite
	$(ROS_UNDERLAY) && $(PY) -m pytest -q test

# The same checks as test/test_lint.py and .pre-commit-config.yaml; contracts in .importlinter.
lint: $(STAMPS)/core ## ruff check, ruff format --check and the import contracts (lint-imports)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(VENV)/bin/lint-imports

format: $(STAMPS)/core ## ruff format the tree and apply ruff's safe fixes
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

bench: setup ## core speed benchmark
	$(PY) bench/core_speed.py

# The paper's section 3 move: [1.8, 0, 0.8] -> [1.8, 0, 1.5] m, modified trapezoid, 300 kg.
DEMO_MOVE := --start 1.8 0 0.8 --goal 1.8 0 1.5 --duration 1.0 --payload 300
demo: $(STAMPS)/core ## the paper's move: table, CSV and Fig-7 plot under out/
	@mkdir -p out
	$(VENV)/bin/pt1300 move $(DEMO_MOVE) --model full --csv out/paper_move_full.csv \
		--plot out/paper_move_full.png
	$(VENV)/bin/pt1300 move $(DEMO_MOVE) --model paper --csv out/paper_move_paper.csv \
		--plot out/paper_move_paper.png
	@echo "wrote out/paper_move_{full,paper}.{csv,png}"

clean: ## remove .venv, the ROS workspace, out/ and the caches
	rm -rf $(VENV) build install log out .pytest_cache .ruff_cache .import_linter_cache
