# Two commands on a fresh machine (see README):
#   make solve      installs into .venv and runs eyehand-solve --config configs/default.yaml
#   make test-all   installs the test extras into .venv and runs the whole suite (what CI runs)
# For development:
#   make test         the fast tier (-m "not slow": a few minutes on 2 cores)
#   make docs         the documentation site, mkdocs build --strict (warnings are errors) into site/
#   make test-latest  the fast tier in .venv-latest with the newest release of every dependency
#   make lock         rewrites requirements/constraints.txt from a fresh venv of the newest releases
# .venv installs the versions pinned in requirements/constraints.txt (pip's -c: a constraint pins a
# package's version when it is installed, it installs nothing by itself).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
LATEST := .venv-latest
LOCKVENV := .venv-lock
CONSTRAINTS := requirements/constraints.txt
EXTRAS := test,docs

.PHONY: solve test test-all test-latest docs lock install clean

$(BIN)/.installed: pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade -c $(CONSTRAINTS) pip
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e '.[$(EXTRAS)]'
	touch $@

install: $(BIN)/.installed

solve: $(BIN)/.installed
	$(BIN)/eyehand-solve --config configs/default.yaml

# -n 2 --dist loadfile: both cores (pytest-xdist), each test module on one worker (its shared
# fixtures are built once).  XDIST= runs in one process (e.g. to debug a failure).
XDIST ?= -n 2 --dist loadfile

test: $(BIN)/.installed
	$(BIN)/python -m pytest -q -m "not slow" $(XDIST)

test-all: $(BIN)/.installed
	$(BIN)/python -m pytest -q --durations=15 $(XDIST)

# NO_MKDOCS_2_WARNING: mkdocs-material's banner about its own end of life (not about these docs)
docs: $(BIN)/.installed
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# Drift: the same fast tier on the newest releases (no constraints), after a table of what differs
# from the lock.  A failure here with `make test` green is a new release that breaks us.
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e '.[test]'
	$(LATEST)/bin/python scripts/lock_drift.py $(CONSTRAINTS)
	$(LATEST)/bin/python -m pytest -q -m "not slow" -p no:cacheprovider $(XDIST)

lock:
	rm -rf $(LOCKVENV)
	$(PYTHON) -m venv $(LOCKVENV)
	$(LOCKVENV)/bin/python -m pip install --quiet --upgrade pip
	$(LOCKVENV)/bin/python -m pip install --quiet '.[$(EXTRAS)]'
	$(LOCKVENV)/bin/python scripts/lock_drift.py --write $(CONSTRAINTS)
	rm -rf $(LOCKVENV)

clean:
	rm -rf $(VENV) $(LATEST) $(LOCKVENV) runs site
