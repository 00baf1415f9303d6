# Everything a fresh machine needs: `make demo` and `make test` install into .venv themselves.
# `make install` (and so demo, bench, ...) installs the runtime dependencies only; `make test`
# adds the test extra (pytest, hypothesis, dask, ruff) and runs the linter before the tests;
# `make bench-anchors` adds the anchors extra (pyscipopt, gurobipy). `make kernels` (part of demo,
# test and bench) compiles the solver's kernels ahead of time, so that no run imports numba.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
ANCHORS_STAMP := $(VENV)/.installed-anchors
AOT_STAMP := $(VENV)/.installed-aot

.PHONY: install kernels test lint demo bench bench-anchors samples docs clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(TEST_STAMP)

$(ANCHORS_STAMP): $(STAMP)
	$(BIN)/pip install --quiet -e '.[anchors]'
	touch $(ANCHORS_STAMP)

$(AOT_STAMP): $(STAMP)
	$(BIN)/pip install --quiet -e '.[aot]'
	touch $(AOT_STAMP)

# the solver's three entry kernels as one extension module (ifdt_cli/solvers/aot.py); it checks
# its own record (sources, versions, CPU) and rebuilds only when that changed. Without a C
# compiler it exits 3, let pass here: the runs then use numba's JIT kernels and its cache (the
# same results, about 0.9 s more at each start). Any other failure stops make.
kernels: $(AOT_STAMP)
	$(BIN)/python -m ifdt_cli.solvers.aot || [ $$? -eq 3 ]

lint: $(TEST_STAMP)
	$(BIN)/ruff check .

test: lint kernels
	$(BIN)/python -m pytest

demo: install kernels
	$(BIN)/python scripts/demo.py

# the solver bench measures the package as it was at BENCH_BASELINE beside this tree, in one run
BENCH_BASELINE ?= 6b7dd42
bench: install kernels
	$(BIN)/python scripts/bench_solver.py --baseline $(BENCH_BASELINE)
	$(BIN)/python scripts/bench_io.py
	$(BIN)/python scripts/bench.py

# ours beside SCIP and Gurobi on the same dyad samples (the anchors extra: pyscipopt, gurobipy)
bench-anchors: $(ANCHORS_STAMP)
	$(BIN)/python scripts/bench_anchors.py
	$(BIN)/python scripts/bench_anchors.py --stride 66

samples: install
	$(BIN)/python scripts/make_samples.py

docs: install
	$(BIN)/python scripts/make_figures.py

clean:
	rm -rf $(VENV) build *.egg-info ifdt_cli/solvers/_kernels_aot*
