# Two set-up commands for a fresh machine (see README):
#   make demo   -> .venv, install, run `nurbsfit demo` into ./demo-out/ (BLAS at one thread: the
#                  search's workers are single-threaded, and two BLAS threads in the parent spin
#                  against them on a 2-core machine; docs/performance.md)
#   make test   -> .venv, install with test extras, run the whole test suite; then the CLI
#                  tests once more in .venv-bare, the bare install (no optional extras)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
BARE := .venv-bare
BARE_PY := $(BARE)/bin/python
#: the tests run again on the bare install: what needs an extra skips there, naming it
BARE_TESTS := tests/test_cli_*.py tests/test_pipeline.py tests/test_demo.py

.PHONY: demo test install bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip

$(BARE_PY):
	$(PYTHON) -m venv $(BARE)
	$(BARE_PY) -m pip install --upgrade pip

demo: $(PY)
	$(PIP) install -e '.[viz]'
	OPENBLAS_NUM_THREADS=1 $(VENV)/bin/nurbsfit demo -o demo-out

test: $(PY) $(BARE_PY)
	$(PIP) install -e '.[test,viz,cad,gismo,iga,dist,las]'
	OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q
	$(BARE_PY) -m pip install -e '.[test-bare]'
	OPENBLAS_NUM_THREADS=1 $(BARE_PY) -m pytest -q -p no:cacheprovider $(BARE_TESTS)

bench: $(PY)
	$(PIP) install -e '.[test,viz]'
	for f in benchmarks/bench_*.py; do $(PY) $$f; done

clean:
	rm -rf $(VENV) $(BARE) demo-out .pytest_cache
