# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-long bench install clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# Real records when ../shared is beside the checkout; a stochastic motion otherwise.
MOTIONS := $(wildcard ../shared/data/ground_motions)

demo: $(STAMP)
	$(VENV)/bin/rths demo -o out $(if $(MOTIONS),--motions $(MOTIONS))

# make test: everything but the sweeps marked long (kept under 10 minutes on 2 cores): one worker per core,
# each test file in one worker (its module fixtures built once), BLAS single-threaded so workers do not contend.
test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -q -p no:cacheprovider -n auto --dist loadfile -m "not long"

# The sweeps: 20 randomized actuators, 20 perturbed servo-hydraulic plants, the force loop on 3 units x 4
# drive errors, and the 5 x 3 campaign matrix (RTHS_MATRIX=1).
test-long: $(STAMP)
	RTHS_MATRIX=1 $(PY) -m pytest -q -p no:cacheprovider -m long

bench: $(STAMP)
	$(PY) -m benchmarks

clean:
	rm -rf out build *.egg-info
