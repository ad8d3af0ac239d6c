# hdtsim: `make demo` runs the default scenario, `make test` runs the tests.
# Both create .venv and install the project (with test extras) when it is
# missing or pyproject.toml changed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO_OUT ?= runs/demo
# the suite runs on 2 pytest-xdist workers (about 9 min on a 2-core machine; serially about 20 min)
TEST_WORKERS ?= 2

.PHONY: venv demo test test-fast bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	@# compile every numba kernel of the package once into ~/.cache/hdtsim/numba ($$NUMBA_CACHE_DIR if set),
	@# so the first run does not spend minutes compiling (docs/lidar.md "Compiled code")
	$(BIN)/python -m hdtsim.lidarsim.precompile
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/hdtsim run hdt1b --out $(DEMO_OUT)
	@echo "demo run directory: $(DEMO_OUT); open $(DEMO_OUT)/validation/report.html"

test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) -m "not slow"

bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) runs .pytest_cache
