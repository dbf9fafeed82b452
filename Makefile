# make demo: create .venv, install taskqp with its viz extra, compile the kernels, run the main demo.
# make test: the same set-up plus the test, bench and docs extras, then ruff, mypy, the docs build and pytest.
# Installs are constrained to requirements.lock (the versions `make test` last passed with; `make lock`
# rewrites it from .venv); `make demo LOCK=` installs the newest versions pyproject.toml allows instead.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PYTEST_ARGS ?=
LOCK   ?= requirements.lock
export NO_MKDOCS_2_WARNING := 1
# pip installs without .pyc (--no-compile, below); each module's first import writes its own. A
# PYTHONDONTWRITEBYTECODE=1 in the caller's environment would stop that, and every later process (the compile's,
# the demo's and the tests' workers) would compile numpy's, scipy's, matplotlib's and pinocchio's Python sources
# again: 2-3 s of CPU each. The recipes run without it.
unexport PYTHONDONTWRITEBYTECODE
# --no-compile: no .pyc for every installed module up front (Python writes those it imports, on first import)
PIP    := $(BIN)/python -m pip install -q --no-compile $(if $(LOCK),-c $(LOCK))
TEST_EXTRAS := test,bench,viz,docs

.PHONY: demo compile test test-min bench lint typecheck docs lock clean

# the pip that `python3 -m venv` bundles is as old as the Python (23.2 with 3.11.7) and spends about 7 s of the
# install below matching wheel tags; the locked pip takes 1 s to install and does not
$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) --upgrade pip

$(VENV)/.installed: pyproject.toml $(LOCK) | $(BIN)/python
	$(PIP) -e ".[viz]"
	touch $@

$(VENV)/.installed-test: pyproject.toml $(LOCK) | $(BIN)/python
	$(PIP) -e ".[$(TEST_EXTRAS)]"
	touch $@ $(VENV)/.installed

compile: $(VENV)/.installed
	$(BIN)/taskqp compile

demo: compile
	$(BIN)/taskqp demo
	@echo "plots, animation and table written to $(CURDIR)/out/"

test: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/mkdocs build --strict --quiet --site-dir site
	$(BIN)/python -m pytest $(PYTEST_ARGS)

typecheck: $(VENV)/.installed-test
	$(BIN)/mypy

docs: $(VENV)/.installed-test
	$(BIN)/mkdocs build --strict --site-dir site
	@echo "documentation written to $(CURDIR)/site/index.html"

lock: $(VENV)/.installed-test
	@echo "# versions \`make test\` passed with; rewritten by \`make lock\` (pyproject.toml keeps the ranges)" > $(LOCK)
	$(BIN)/python -m pip freeze --exclude-editable --all | grep -v -E '^taskqp==' >> $(LOCK)


# make test-min: the suite with every direct dependency (core, test, bench and viz extras) at the lowest version
# pyproject.toml allows, in a fresh .venv-min. uv resolves "lowest-direct" among the binary wheels for this
# Python (their own dependencies at the newest they allow); the result is written to .venv-min/constraints-min.txt.
MIN_VENV := .venv-min
MIN_BIN  := $(MIN_VENV)/bin
# the same three extras as the --extra flags below
MIN_EXTRAS := test,bench,viz

test-min:
	rm -rf $(MIN_VENV)
	$(PYTHON) -m venv $(MIN_VENV)
	$(MIN_BIN)/python -m pip install -q uv
	$(MIN_BIN)/uv pip compile pyproject.toml --extra test --extra bench --extra viz \
		--resolution lowest-direct --only-binary :all: --python $(MIN_BIN)/python --quiet \
		-o $(MIN_VENV)/constraints-min.txt
	$(MIN_BIN)/python -m pip install -q --no-compile -c $(MIN_VENV)/constraints-min.txt -e ".[$(MIN_EXTRAS)]"
	NUMBA_CACHE_DIR=$(CURDIR)/$(MIN_VENV)/numba-cache $(MIN_BIN)/python -m pytest $(PYTEST_ARGS)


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
	rm -rf $(VENV) $(BENCH_VENV) out site build dist *.egg-info
