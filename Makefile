# `make demo` and `make test` work on a fresh machine: the first call creates .venv.
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# two pytest workers on two cores: one BLAS/OpenMP thread each, or they oversubscribe
THREADS := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1

.PHONY: setup demo test test-slow lint format bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, pinned to the CPU wheel: an unpinned torch pulls a CUDA build of several GB
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev]"
	touch $(STAMP)

demo: setup
	$(PY) -m sb3_fed.demo --out out

test: setup
	$(THREADS) $(PY) -m pytest -m "not slow" -n 2

# exit code 5 means "no tests collected", which is not a failure for an optional tier
test-slow: setup
	$(THREADS) $(PY) -m pytest -m slow -n 2 || [ $$? -eq 5 ]

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: setup
	$(PY) benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache .hypothesis
