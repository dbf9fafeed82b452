# make demo: create .venv, install taskqp, run the main demo.  make test: same plus test extras, ruff, pytest.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PYTEST_ARGS ?=

.PHONY: demo test bench lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[test,bench]"
	touch $@ $(VENV)/.installed

demo: $(VENV)/.installed
	$(BIN)/taskqp demo
	@echo "plots, animation and table written to $(CURDIR)/out/"

test: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# make bench: a separate environment (.venv-bench: taskqp + mink + pink + placo, versions in
# benchmarks/constraints-bench.txt), so that placo's pinned pinocchio never replaces the one .venv tests with.
BENCH_VENV := .venv-bench
BENCH_BIN  := $(BENCH_VENV)/bin

.PHONY: bench-env
$(BENCH_VENV)/.installed: pyproject.toml benchmarks/constraints-bench.txt
	$(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_BIN)/python -m pip install -q --upgrade pip
	$(BENCH_BIN)/python -m pip install -q -e ".[bench,placo]" -c benchmarks/constraints-bench.txt
	touch $@

bench-env: $(BENCH_VENV)/.installed

bench: $(BENCH_VENV)/.installed
	$(BENCH_BIN)/taskqp bench

lint: $(VENV)/.installed-test
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) out build dist *.egg-info
