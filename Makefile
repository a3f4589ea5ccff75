# One command each: `make test` and `make sim` set everything up themselves.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SRC := $(wildcard cinepilot sitl)

.PHONY: test lint typecheck pytest unit sim bench evaluate clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check $(SRC) tests
	$(BIN)/ruff format --check $(SRC) tests

typecheck: $(STAMP)
	$(BIN)/mypy $(SRC)

pytest: $(STAMP)
	$(BIN)/pytest -q

# The fast layer only (tests/conftest.py LAYERS): about a minute.
unit: $(STAMP)
	$(BIN)/pytest -q -m unit

test: lint typecheck pytest

sim: $(STAMP)
	$(BIN)/cinepilot sim

bench: $(STAMP)
	$(BIN)/cinepilot bench

evaluate: $(STAMP)
	$(BIN)/cinepilot evaluate

clean:
	rm -rf $(VENV) build *.egg-info .mypy_cache .pytest_cache .ruff_cache
