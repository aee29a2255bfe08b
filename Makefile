# Both targets set everything up from nothing but Python 3.11: they create or refresh .venv,
# install the CPU build of torch first (a bare torch requirement would pull a CUDA build),
# then the package with its dev and extra-optimizers extras (the tests use both), then run.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: compare test lint setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev,extra-optimizers]"
	touch $(STAMP)

# Rerun the committed problem suite (every problem x every optimiser x seeds 0-4 at 20 x dim
# evaluations per run) into the git-ignored out/verify/suite/ and check it against
# results/suite/: exactly on the versions and platform that made it, within stated statistical
# tolerances elsewhere; exit 1 with the differences listed when it does not agree. A rerun there
# resumes. Regenerating the committed tables is `python experiments/compare.py`.
compare: $(STAMP)
	$(PY) experiments/compare.py --verify results/suite

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

test: lint
	$(PY) -m pytest

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
