# Set-up and checks for a fresh machine that has only Python and pip.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.hcce-installed

.PHONY: test demo lint format bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check --no-cache src tests benchmarks
	$(VENV)/bin/ruff format --no-cache --check src tests benchmarks

test: lint
	$(PY) -m pytest -n 2 -q

# Stages 0, 1 and 2 at demo size, each seeding the next, then replay figures (runs/demo).
demo: $(STAMP)
	$(VENV)/bin/hcce demo --out runs/demo

format: $(STAMP)
	$(VENV)/bin/ruff format src tests benchmarks
	$(VENV)/bin/ruff check --fix src tests benchmarks

bench: $(STAMP)
	$(VENV)/bin/hcce bench network

clean:
	rm -rf $(VENV) .pytest_cache .jax_cache build src/*.egg-info
