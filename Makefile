# The two commands a new user needs: `make demo` and `make test`. Both create the
# virtual environment from pyproject.toml when it is missing or older than pyproject.toml.
# `make test-fast`: only the quick in-process tests (not marked `process` or `slow`), in about a minute.
# `make test-slow`: the long in-process checks (`slow`: the compiled control cycle against the
# Python one over a million states and a 130 s run), about 2 minutes; CI runs it after `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test test-fast test-slow install clean

$(STAMP): pyproject.toml setup.py omni_bridge/servo.c omni_hil/control/_step.c
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/omni-hil demo --duration 30 --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not process and not slow"

clean:
	rm -rf $(VENV) out build dist *.egg-info
