# pa10-servo: `make serve` sets up and starts the server; `make test` sets up and runs the checks.
# `make setup` installs what the server needs; `make setup-test` adds the test and lint tools
# and the `cluster` extra (Ray), whose study backend the tests run on a local Ray instance.
# Both install the versions pinned in constraints.txt (`make lock` refreshes it).
VENV    ?= .venv
PYTHON  ?= python3
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
CONSTRAINTS := constraints.txt
PIP     := $(BIN)/pip install --quiet -c $(CONSTRAINTS)
HOST    ?= 127.0.0.1
PORT    ?= 8000
VIEW_PORT ?= 8080

# pytest-xdist: one worker per core; tests that share a server or a browser stay together
PYTEST_ARGS ?= -n auto --dist loadgroup --durations=30

.PHONY: setup setup-test serve test lint typecheck pytest test-unit test-api test-e2e reproduce bench lock clean

setup: $(STAMP)

$(STAMP): pyproject.toml $(CONSTRAINTS) scripts/install-system-deps.sh
	bash scripts/install-system-deps.sh runtime
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(PIP) -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(PIP) -e '.[test,cluster]'
	touch $(TEST_STAMP)

setup-test: $(TEST_STAMP)
	bash scripts/install-system-deps.sh test

serve: setup
	$(BIN)/pa10-servo serve --host $(HOST) --port $(PORT) --viser-port $(VIEW_PORT)

lint: $(TEST_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

typecheck: $(TEST_STAMP)
	$(BIN)/mypy

pytest: setup-test
	$(BIN)/pytest $(PYTEST_ARGS)

test-unit: $(TEST_STAMP)
	$(BIN)/pytest $(PYTEST_ARGS) tests/unit

test-api: $(TEST_STAMP)
	$(BIN)/pytest $(PYTEST_ARGS) tests/api

test-e2e: setup-test
	$(BIN)/pytest $(PYTEST_ARGS) tests/e2e

test: lint typecheck pytest

reproduce: setup
	$(BIN)/pa10-servo reproduce --out results

bench: setup
	$(BIN)/python bench/perf.py

# Resolve every dependency (runtime, test, cluster) of pyproject.toml into constraints.txt, for
# every platform and Python >= 3.11, keeping the current pins that still fit (`make lock
# UPGRADE=1`: the newest releases), and the server's own share of it into requirements.txt
# (what the container image installs). Commit both; `make setup` installs from them.
UV_COMPILE = $(BIN)/uv pip compile pyproject.toml --universal --quiet \
	--custom-compile-command 'make lock' $(if $(UPGRADE),--upgrade)

lock: $(TEST_STAMP)
	$(UV_COMPILE) --all-extras --output-file $(CONSTRAINTS)
	$(UV_COMPILE) --constraint $(CONSTRAINTS) --output-file requirements.txt

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis
