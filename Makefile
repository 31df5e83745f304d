# adaptarm: the two commands are `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
NATIVE_SRC := CMakeLists.txt $(shell find cpp -name '*.cpp' -o -name '*.hpp' -o -name 'CMakeLists.txt' -o -name '*.py' | grep -v '^cpp/build/')
BUILD_DEPS := 'scikit-build-core>=0.10' 'nanobind>=2.0' 'pin>=3.0' cmeel-eigen cmeel-urdfdom-headers
EXTRAS := test,mujoco,distributed,robots,dataframes,viz

.PHONY: install run test lint bench fuzz clean

# One pip install, the same path as `pip install .`: scikit-build-core builds the native core
# (cpp/) and installs it with the Python package (editable: src/ is used in place). The build
# tools are installed first and the build is not isolated, so that it compiles against the
# same pin wheel the package runs on, in the persistent build/ folder: a re-install after a
# C++ change recompiles only what changed.
$(STAMP): pyproject.toml $(NATIVE_SRC)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q $(BUILD_DEPS)
	$(BIN)/python -m pip install -q --no-build-isolation -e '.[$(EXTRAS)]'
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
	rm -rf results .pytest_cache build src/*.egg-info cpp/build
