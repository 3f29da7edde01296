# `make demo` and `make test` work on a fresh machine: the first call creates .venv.
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# two pytest workers on two cores: one BLAS/OpenMP thread each, or they oversubscribe
THREADS := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1

.PHONY: setup setup-scale demo test test-slow test-scale lint format bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, pinned to the CPU wheel: an unpinned torch pulls a CUDA build of several GB
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev]"
	touch $(STAMP)

# the optional scale-out engines (Ray Tune, Flower): only `make test-scale` needs them
SCALE_STAMP := $(VENV)/.installed-scale
setup-scale: $(SCALE_STAMP)

$(SCALE_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev,ray,flower]"
	touch $(SCALE_STAMP)

demo: setup
	$(PY) -m sb3_fed.demo --out out

test: setup
	$(THREADS) $(PY) -m pytest -m "not slow and not ray and not flower" -n 2

# exit code 5 means "no tests collected", which is not a failure for an optional tier
test-slow: setup
	$(THREADS) $(PY) -m pytest -m "slow and not ray and not flower" -n 2 || [ $$? -eq 5 ]

# Ray and Flower start their own worker processes: one pytest process, telemetry off
test-scale: setup-scale
	FLWR_TELEMETRY_ENABLED=0 RAY_USAGE_STATS_ENABLED=0 $(THREADS) $(PY) -m pytest -m "ray or flower" || [ $$? -eq 5 ]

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
