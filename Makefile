# Two commands on a fresh machine (see README):
#   make solve   installs into .venv and runs eyehand-solve --config configs/default.yaml
#   make test    installs the test extras into .venv and runs the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: solve test install clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

install: $(BIN)/.installed

solve: $(BIN)/.installed
	$(BIN)/eyehand-solve --config configs/default.yaml

test: $(BIN)/.installed
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) runs
