# pa10-servo: `make serve` sets up and starts the server; `make test` sets up and runs the checks.
VENV    ?= .venv
PYTHON  ?= python3
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
HOST    ?= 127.0.0.1
PORT    ?= 8000
VIEW_PORT ?= 8080

.PHONY: setup setup-test serve test lint typecheck pytest reproduce bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/install-system-deps.sh
	bash scripts/install-system-deps.sh runtime
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

setup-test: setup
	bash scripts/install-system-deps.sh test

serve: setup
	$(BIN)/pa10-servo serve --host $(HOST) --port $(PORT) --viser-port $(VIEW_PORT)

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

typecheck: setup
	$(BIN)/mypy

pytest: setup-test
	$(BIN)/pytest

test: lint typecheck pytest

reproduce: setup
	$(BIN)/pa10-servo reproduce --out results

bench: setup
	$(BIN)/python bench/perf.py

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis
