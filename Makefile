# Both targets set everything up from nothing but Python 3.11: they create or refresh .venv,
# install torch first at the version pinned in requirements.lock (`pip install torch==X`: pip
# takes the wheel its configuration finds for that version; on this project's build machine
# that is the CPU build torch 2.13.0+cpu from a local wheel directory, while PyPI alone gives a
# CUDA build on Linux: to get the CPU build there, see docs/getting-started.md), then the exact
# versions of requirements.lock (those that made results/), then the package itself with its
# dev and extra-optimizers extras (the tests use both) and no further deps.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: compare test test-long lint docs setup lock clean

setup: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$$(grep -i '^torch==' requirements.lock)"
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps -e ".[dev,extra-optimizers]"
	touch $(STAMP)

# Rewrites requirements.lock from what .venv has now (after changing a dependency in
# pyproject.toml: install it into .venv, then `make lock`); the file's comment lines are kept,
# torch loses its local "+cpu" label so that the pin also matches the CPU index's wheel.
lock:
	test -x $(PY)
	{ grep '^#' requirements.lock; \
	  $(PY) -m pip freeze --all --exclude-editable | grep -v -i '^pip==' \
	  | sed -E 's/^(torch==[^+]*)\+[a-z0-9.]+$$/\1/'; } > requirements.lock.tmp
	mv requirements.lock.tmp requirements.lock

# Rerun the committed problem suite (every problem x every optimiser x seeds 0-4 at 20 x dim
# evaluations per run) into the git-ignored out/verify/suite/ and check it against
# results/suite/: exactly on the versions and platform that made it, within stated statistical
# tolerances elsewhere; exit 1 with the differences listed when it does not agree. A rerun there
# resumes. Regenerating the committed tables is `python experiments/compare.py`. ARGS passes
# further flags through, e.g. make compare ARGS="--no-progress --workers 1".
compare: $(STAMP)
	$(PY) experiments/compare.py --verify results/suite $(ARGS)

# The manual (docs/, mkdocs.yml) as HTML in the git-ignored out/site/; any warning fails it.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --site-dir out/site

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

# The tests but those marked slow (a fast test of each capability stays); test-long: all of them.
# Both run in parallel worker processes (pytest-xdist), one per core, at most 4.
test: lint
	$(PY) -m pytest -m "not slow" --numprocesses=auto --maxprocesses=4

test-long: lint
	$(PY) -m pytest --numprocesses=auto --maxprocesses=4

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
