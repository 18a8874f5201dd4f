# Two commands do all the set-up on a fresh machine:
#   make run    create .venv if needed, install lemsim, run the default scenario
#   make test   create .venv if needed, install lemsim with test extras, run the tests
PYTHON ?= python3
VENV ?= .venv
BIN = $(VENV)/bin
STAMP = $(VENV)/.lemsim-installed

.PHONY: run test bench docs clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,station]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/lemsim run

# the suite runs in TEST_WORKERS processes (pytest-xdist, whole modules per worker so that a
# module's compiled loops are shared by its tests): the CPUs this process may use, at most 4
# (each worker holds a few GB of compiled code); TEST_WORKERS=0 runs it in this process
TEST_WORKERS ?= $(shell $(PYTHON) -c "import os; print(min(4, len(os.sched_getaffinity(0))))")

test: $(STAMP)
	$(BIN)/python -m pytest -q --durations=12 -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_foundation.py
	$(BIN)/python benchmarks/bench_lambert.py

docs: $(STAMP)
	$(BIN)/python -m lemsim.sim.telemetry > docs/telemetry.md
	$(BIN)/python -m lemsim.sim.paramdoc > docs/parameters.md
	$(BIN)/python -m lemsim.sim.malfunctions > docs/malfunctions.md

clean:
	rm -rf $(VENV) runs
