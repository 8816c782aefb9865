# contractflight: the two set-up commands (README) and the benchmarks.
# Each target creates .venv when absent and installs the project into it (editable).
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test lint bench install clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/contractflight demo

# lint: ruff (rules in pyproject.toml [tool.ruff]) and mypy ([tool.mypy]) over the whole tree.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# test: lint first (a lint failure stops here), then the suite (README, "What make test runs").
test: lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m tests.bench.run --out BENCHMARKS.md

clean:
	rm -rf $(VENV) build *.egg-info
