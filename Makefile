# The two quick-start commands (README): `make demo` and `make test`.
# Both create .venv and install the project on first use.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test lint bench

$(VENV)/.installed: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,learn]"  # learn: torch, for the training tests (pyproject.toml)
	touch $@

demo: $(VENV)/.installed
	$(BIN)/flightsamp demo

# two workers: the fresh-venv tests wait on pip and the disk while the other worker runs the CPU-bound ones;
# loadgroup hands the tests out one at a time in collection order (a module sharing a module-scoped fixture as one
# unit), and tests/conftest.py puts the two fresh-venv tests first, so they start at once, one on each worker
test: $(VENV)/.installed
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --no-loadscope-reorder

lint: $(VENV)/.installed
	$(BIN)/ruff check flightsamp tests tools sim

bench: $(VENV)/.installed
	$(BIN)/python tools/bench/tubes.py --json out/bench_tubes.json

# the README's demo numbers and picture, from a run of the demo (tools/docs/readme_numbers.py)
.PHONY: docs
docs: $(VENV)/.installed
	$(BIN)/python tools/docs/readme_numbers.py
