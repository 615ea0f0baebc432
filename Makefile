# The two commands a new user needs: `make demo` and `make test`. Both create the
# virtual environment from pyproject.toml when it is missing or older than pyproject.toml.
# `make test`: every test but the `slow` ones, on up to 4 cores (pytest-xdist); `make test-fast`:
# only the quick in-process tests (not marked `process`, `long` or `slow`); `make test-slow`: the
# checks of a minute or more (`slow`), one at a time, as they time real loops. CI runs `make test`
# then `make test-slow`, with a fresh HOME (.ci/run). The README gives the measured times.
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

# Workers: this machine's cores (nproc), at most 4; `make test WORKERS=1` runs one at a time.
WORKERS ?= $(shell n=$$(nproc 2>/dev/null || echo 1); [ "$$n" -gt 4 ] && n=4; echo $$n)
PARALLEL = -n $(WORKERS) --dist worksteal

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" $(PARALLEL)

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not process and not slow and not long" $(PARALLEL)

clean:
	rm -rf $(VENV) out build dist *.egg-info
