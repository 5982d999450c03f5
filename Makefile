# Set-up and checks for a fresh machine that has only Python and pip.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.hcce-installed
DEMO_STAMP := $(VENV)/.hcce-demo-installed

.PHONY: test demo lint format bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

# The demo needs the package and matplotlib (figures, report) only, not the dev tools.
$(DEMO_STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[plot]'
	touch $(DEMO_STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check --no-cache src tests benchmarks examples
	$(VENV)/bin/ruff format --no-cache --check src tests benchmarks examples

test: lint
	$(PY) -m pytest -n 2 -q

# Stage 0 at full scale (it learns), stages 1 and 2 at demo size, each seeding the next,
# then the shipped stage-2 champion on fresh lifetimes, figures and a report (runs/demo).
demo: $(DEMO_STAMP)
	$(VENV)/bin/hcce demo --out runs/demo

format: $(STAMP)
	$(VENV)/bin/ruff format src tests benchmarks examples
	$(VENV)/bin/ruff check --fix src tests benchmarks examples

bench: $(STAMP)
	$(VENV)/bin/hcce bench network

clean:
	rm -rf $(VENV) .pytest_cache .jax_cache build src/*.egg-info
