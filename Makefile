# Everything a fresh machine needs: `make demo` and `make test` install into .venv themselves.
# `make install` (and so demo, bench, ...) installs the runtime dependencies only; `make test`
# adds the test extra (pytest, pytest-xdist, hypothesis, dask, ruff, the Foxglove SDK) and
# runs the linter before the tests; `make bench` adds the foxglove extra (MCAP results), `make
# bench-anchors` the anchors extra (pyscipopt, gurobipy). The solver's kernels compile into numba's cache while
# pip installs (else on their first use); `make clean-cache` drops that cache.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
ANCHORS_STAMP := $(VENV)/.installed-anchors
FOXGLOVE_STAMP := $(VENV)/.installed-foxglove
# numba's cache notices an edit only in a kernel's own file, not in the files of the kernels it
# calls: an edit to any kernel source drops the cache of them all (before demo, test and bench)
KERNEL_CACHE := ifdt_cli/solvers/kernels/__pycache__
KERNEL_STAMP := $(KERNEL_CACHE)/.sources
LIVE_STAMP := $(VENV)/.installed-live
PIP := $(BIN)/pip install --quiet
KERNEL_DEPENDENCIES := $(shell grep -oE '"(numpy|numba)[^"]*"' pyproject.toml | tr -d '"')

.PHONY: install test lint demo bench bench-anchors samples docs clean clean-cache

install: $(STAMP)

# the solver's kernels need only numpy and numba: installed first, they compile into numba's
# cache (for the first run) while pip installs the rest, $(1): the package with its extras
define install_beside_the_kernels
	$(PYTHON) -m venv $(VENV)
	$(PIP) $(foreach dependency,$(KERNEL_DEPENDENCIES),'$(dependency)')
	$(BIN)/python -m ifdt_cli.solvers.compiled & compiling=$$!; \
	$(PIP) -e $(1) || { kill $$compiling; exit 1; }; wait $$compiling || true
endef

$(STAMP): pyproject.toml ifdt_cli/version.py | $(KERNEL_STAMP)
	$(call install_beside_the_kernels,.)
	touch $(STAMP)

# the test extra in the same pass: its pip too runs beside the compile
$(TEST_STAMP): pyproject.toml ifdt_cli/version.py | $(KERNEL_STAMP)
	$(call install_beside_the_kernels,'.[test]')
	touch $(STAMP) $(TEST_STAMP)

$(ANCHORS_STAMP): $(STAMP)
	$(PIP) -e '.[anchors]'
	touch $(ANCHORS_STAMP)

$(FOXGLOVE_STAMP): $(STAMP)
	$(PIP) -e '.[foxglove]'
	touch $(FOXGLOVE_STAMP)

$(KERNEL_STAMP): $(wildcard ifdt_cli/solvers/kernels/*.py)
	rm -f $(KERNEL_CACHE)/*.nbi $(KERNEL_CACHE)/*.nbc
	mkdir -p $(KERNEL_CACHE) && touch $@

$(LIVE_STAMP): $(STAMP)
	$(PIP) -e '.[live]'
	touch $(LIVE_STAMP)

clean-cache:
	rm -f $(KERNEL_CACHE)/*.nbi $(KERNEL_CACHE)/*.nbc $(KERNEL_STAMP)

lint: $(TEST_STAMP)
	$(BIN)/ruff check .

# one test process per core: most tests are one-threaded (see docs/performance.md, "Start-up")
test: lint $(KERNEL_STAMP)
	$(BIN)/python -m pytest -n auto

demo: install $(KERNEL_STAMP)
	$(BIN)/python scripts/demo.py

# the solver bench measures the package as it was at BENCH_BASELINE beside this tree, in one run;
# the corpus bench (23 simulated trials, whole `ifdt decompose` processes) beside
# CORPUS_BASELINE, the last release (0.3.0)
BENCH_BASELINE ?= 6b7dd42
CORPUS_BASELINE ?= bcc5a7c
bench: install $(KERNEL_STAMP) $(FOXGLOVE_STAMP) $(LIVE_STAMP)
	$(BIN)/python scripts/bench_startup.py --baseline $(BENCH_BASELINE)
	$(BIN)/python scripts/bench_corpus.py --baseline $(CORPUS_BASELINE)
	$(BIN)/python scripts/bench_solver.py --baseline $(BENCH_BASELINE)
	$(BIN)/python scripts/bench_io.py
	$(BIN)/python scripts/bench_mcap.py
	$(BIN)/python scripts/bench.py
	$(BIN)/python scripts/bench_online.py
	$(BIN)/python scripts/bench_wrench.py

# ours beside SCIP and Gurobi on the same dyad samples, consecutive and spread (cold), on random
# configurations in 3-D and 2-D, each its own call, and on the samples of the two wrench layouts
# (the anchors extra: pyscipopt, gurobipy)
bench-anchors: $(ANCHORS_STAMP) $(KERNEL_STAMP)
	$(BIN)/python scripts/bench_anchors.py
	$(BIN)/python scripts/bench_anchors.py --stride 66
	$(BIN)/python scripts/bench_anchors.py --random 2 --samples 200
	$(BIN)/python scripts/bench_anchors.py --random 3 --samples 200
	$(BIN)/python scripts/bench_anchors.py --layout handles-2 --samples 100
	$(BIN)/python scripts/bench_anchors.py --layout soft-fingers-3 --samples 100

samples: install
	$(BIN)/python scripts/make_samples.py

docs: install
	$(BIN)/python scripts/make_figures.py

clean: clean-cache
	rm -rf $(VENV) build *.egg-info
