# Quick start: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo test lint bench clean

venv: $(STAMP)

# pip's own output shows what is downloaded and installed; the step is timed.
$(STAMP): pyproject.toml
	@echo "== creating $(VENV): teleid and numpy, scipy, click, matplotlib, h5py; pytest, hypothesis; ruff, mypy"
	@echo "   (about 30-60 s on a fresh machine, downloads from PyPI)"
	@start=$$(date +%s); \
	$(PYTHON) -m venv $(VENV) && \
	$(BIN)/python -m pip install --upgrade pip && \
	$(BIN)/python -m pip install -e '.[test,dev]' && \
	touch $(STAMP) && \
	echo "== $(VENV) ready in $$(( $$(date +%s) - start )) s"

demo: $(STAMP)
	$(BIN)/python -m cli.demo demo-out

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check sysid cli tests benchmarks .ci
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) demo-out bench-out .pytest_cache .hypothesis .mypy_cache .ruff_cache
