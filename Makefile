# Both targets set everything up from nothing but Python 3.11: they create or refresh .venv,
# install the CPU build of torch first (a bare torch requirement would pull a CUDA build),
# then the package with its dev and extra-optimizers extras (the tests use both), then run.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: compare test test-long lint setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev,extra-optimizers]"
	touch $(STAMP)

# The problem suite: every problem x every optimiser x seeds 0-4 at 20 x dim evaluations per
# run, into results/suite/ (about 9 min on 2 cores); a rerun only rewrites the tables.
compare: $(STAMP)
	$(PY) experiments/compare.py

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

# The tests but those marked slow (a fast test of each capability stays); test-long: all of them.
test: lint
	$(PY) -m pytest -m "not slow"

test-long: lint
	$(PY) -m pytest

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
