# Two entry points: `make demo` (set up, then run the main job on its embedded default)
# and `make test` (set up, then run the test suite). Both create .venv on first use.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# Find a Python 3.12: $PYTHON312, python3.12 on PATH, pyenv, uv-managed, then the usual prefixes.
PYTHON312 ?= $(shell for c in python3.12 $$(pyenv root 2>/dev/null)/versions/3.12*/bin/python3.12 \
	$$HOME/.pyenv/versions/3.12*/bin/python3.12 $$HOME/.local/share/uv/python/cpython-3.12*/bin/python3.12 \
	/usr/local/bin/python3.12 /usr/bin/python3.12 /opt/homebrew/bin/python3.12; do \
	p=$$(command -v $$c 2>/dev/null) && "$$p" -c 'import sys; assert sys.version_info[:2]==(3,12)' 2>/dev/null && { echo $$p; break; }; done)

.PHONY: setup demo test test-fast lint bench clean

$(STAMP): pyproject.toml
	@if [ -z "$(PYTHON312)" ]; then echo "error: Python 3.12 not found (LeRobot 0.7 needs it). Install it (e.g. 'pyenv install 3.12' or 'uv python install 3.12') or pass PYTHON312=/path/to/python3.12." >&2; exit 1; fi
	$(PYTHON312) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e ".[libero,training,ray,test]"
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(VENV)/bin/phasecure demo

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(PY) -m pytest

# For development: the tests that need no simulator and no lerobot-train subprocess.
test-fast: lint
	$(PY) -m pytest -m "not libero and not slow"

# Every benchmark but bench_cells.py, which re-runs 30 committed experiment cells (about 45 min
# on 2 cores) and needs the paper's datasets.
bench: setup
	for b in $(filter-out benchmarks/bench_cells.py,$(wildcard benchmarks/bench_*.py)); do $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) outputs
