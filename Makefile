# adaptarm: the two commands are `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
NATIVE := $(VENV)/.native-installed
NATIVE_SRC := $(shell find cpp -name '*.cpp' -o -name '*.hpp' -o -name 'CMakeLists.txt' -o -name '*.py' -o -name 'pyproject.toml' | grep -v '^cpp/build/')

.PHONY: install run test lint bench fuzz clean

# Idempotent: re-installs only when pyproject.toml changes.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,mujoco,distributed,robots,dataframes,viz]'
	touch $(STAMP)

# The native core (cpp/): built against the pin wheel installed above (hence no build
# isolation), in the persistent cpp/build/ so that a re-install recompiles only what changed.
$(NATIVE): $(STAMP) $(NATIVE_SRC)
	$(BIN)/python -m pip install -q 'scikit-build-core>=0.10' 'nanobind>=2.0' cmeel-eigen cmeel-urdfdom-headers
	$(BIN)/python -m pip install -q --no-build-isolation ./cpp
	touch $(NATIVE)

install: $(STAMP) $(NATIVE)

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
	rm -rf results .pytest_cache build src/*.egg-info cpp/build
