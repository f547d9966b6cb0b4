# Two commands do all the set-up on a fresh machine with only Python 3.11+:
#   make demo   -- create .venv, install, fly the paper's obstacle mission on the bundled simulator
#   make test   -- create .venv if needed, install the test extras, run ruff, mypy and pytest
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	PYTHONWARNINGS=ignore $(BIN)/python -m pip install --quiet --upgrade pip
	PYTHONWARNINGS=ignore $(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job: five simulated fixed-wing aircraft on loopback UDP (accelerated time), flown
# over MAVLink by the guidance service on the paper's obstacle mission (Fig. 8).
demo: $(STAMP)
	$(BIN)/guidance fly --sim missions/paper-fig8-obstacles.yaml --out out/demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

test: lint typecheck
	$(BIN)/pytest

# Benchmarks print their figures and append them to bench/RESULTS.md (minutes; not tests).
bench: $(STAMP)
	for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
