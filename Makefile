# The two commands a new user needs: `make demo` and `make test`. Both create the
# virtual environment from pyproject.toml when it is missing or older than pyproject.toml.
# `make test-fast`: only the quick in-process tests (not marked `process` or `slow`), in about a minute.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test test-fast install clean

$(STAMP): pyproject.toml setup.py omni_bridge/servo.c omni_hil/control/_step.c
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/omni-hil demo --duration 30 --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not process and not slow"

clean:
	rm -rf $(VENV) out build dist *.egg-info
