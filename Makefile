# adaptarm: the two commands are `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install run test lint bench fuzz clean

# Idempotent: re-installs only when pyproject.toml changes.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,mujoco,distributed,robots]'
	touch $(STAMP)

install: $(STAMP)

run: install
	$(BIN)/adaptarm reproduce --out results

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest -q

bench: install
	$(BIN)/adaptarm bench --quick --json results/bench.json

fuzz: install
	$(BIN)/python benchmarks/fuzz.py docs/reliability.md

clean:
	rm -rf results .pytest_cache build src/*.egg-info
