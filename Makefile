# Quick start: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo test test-slow lint bench readme lock clean

venv: $(STAMP)

# The versions are the ones constraints.txt pins (make lock regenerates it); pip's own output shows
# what is downloaded and installed, and the step is timed.
$(STAMP): pyproject.toml constraints.txt
	@echo "== creating $(VENV): teleid and numpy, scipy, click, matplotlib, h5py; pytest, hypothesis, pytest-xdist; ruff, mypy"
	@echo "   (about 30-60 s on a fresh machine, downloads from PyPI; versions from constraints.txt)"
	@start=$$(date +%s); \
	$(PYTHON) -m venv $(VENV) && \
	$(BIN)/python -m pip install -c constraints.txt --upgrade pip && \
	$(BIN)/python -m pip install -c constraints.txt -e '.[test,dev]' && \
	touch $(STAMP) && \
	echo "== $(VENV) ready in $$(( $$(date +%s) - start )) s"

demo: $(STAMP)
	$(BIN)/python -m cli.demo demo-out

# The fast tier, on every core (pytest-xdist, a test file per worker so that its fixtures are made
# once); the slow science checks (many random rigs, the demo end
# to end) are make test-slow.
test: $(STAMP)
	@start=$$(date +%s); \
	$(BIN)/python -m pytest -q -n auto --dist loadfile -m "not slow" && \
	echo "== make test: $$(( $$(date +%s) - start )) s"

test-slow: $(STAMP)
	@start=$$(date +%s); \
	$(BIN)/python -m pytest -q -n auto --dist loadfile -m slow && \
	echo "== make test-slow: $$(( $$(date +%s) - start )) s"

lint: $(STAMP)
	$(BIN)/ruff check sysid cli tests benchmarks tools .ci
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

# The README's generated sections from the code and the recorded demo report and timings
# (tools/readme.py measure records new ones: it runs .ci/run and make demo).
readme: $(STAMP)
	$(BIN)/python tools/readme.py update

# Newest releases of every dependency and tool into constraints.txt, from a scratch environment.
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --upgrade pip
	.lock-venv/bin/python -m pip install -e '.[test]' ruff mypy
	{ echo "# The versions make installs (make venv) and CI tests and lints with: pip freeze of a fresh"; \
	  echo "# 'pip install -e .[test,dev]'. Regenerate with 'make lock' (then run make lint test and commit)."; \
	  echo "pip==$$(.lock-venv/bin/python -m pip --version | cut -d' ' -f2)"; \
	  .lock-venv/bin/python -m pip freeze --exclude-editable; } > constraints.txt
	sed -i -E "s/\"ruff==[^\"]*\"/\"ruff==$$(.lock-venv/bin/ruff --version | cut -d' ' -f2)\"/; \
	           s/\"mypy==[^\"]*\"/\"mypy==$$(.lock-venv/bin/python -m pip show mypy | sed -n 's/^Version: //p')\"/" pyproject.toml
	rm -rf .lock-venv
	@echo "== constraints.txt and pyproject.toml's ruff and mypy pins rewritten: run make lint test, then commit both"

clean:
	rm -rf $(VENV) demo-out bench-out .pytest_cache .hypothesis .mypy_cache .ruff_cache .lock-venv
