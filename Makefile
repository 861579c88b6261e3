# The two README commands: `make demo` (main job on built-in defaults) and `make test`.
# Each sets up .venv with the pinned dependencies of requirements.lock on first use.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
RAY_STAMP := $(VENV)/.installed-sweep

.PHONY: demo test test-all test-ray lint bench mutation clean

$(STAMP): requirements.lock pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found (Python 3.11 is required)"; exit 2; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/stabletracker demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

# The `sweep` extra (Ray, pinned in requirements-sweep.lock) for `sweep --engine ray` and its tests.
$(RAY_STAMP): $(STAMP) requirements-sweep.lock
	$(BIN)/python -m pip install --quiet -r requirements-sweep.lock
	touch $(RAY_STAMP)

test-all: $(STAMP) $(RAY_STAMP)
	HYPOTHESIS_PROFILE=thorough $(BIN)/python -m pytest -q -m ""

# `sweep --engine ray` end to end on a local Ray instance (tests/test_sweep_ray.py).
test-ray: $(RAY_STAMP)
	$(BIN)/python -m pytest -q -m ray

# Mutation testing of the whole package with mutmut, one group of modules (and its matching test
# files) at a time under build/mutation (benchmarks/mutation.py, 146 min here on 2026-12-25); not part of `make test`.
# Prints the score per module (docs/testing.md).
mutation: $(STAMP)
	$(BIN)/python -m pip install --quiet mutmut==3.10.0
	$(BIN)/python benchmarks/mutation.py

# One group: make mutation-dynamics, mutation-warmup, mutation-task, mutation-shac, mutation-evaluation,
# mutation-deploy, mutation-sensing, mutation-perturb, mutation-policy, mutation-trim, mutation-runs,
# mutation-rollout, mutation-planner, mutation-planner-policy.
mutation-%: $(STAMP)
	$(BIN)/python -m pip install --quiet mutmut==3.10.0
	$(BIN)/python benchmarks/mutation.py $*

lint: $(STAMP)
	$(BIN)/ruff check stabletracker tests benchmarks

bench: $(STAMP)
	$(BIN)/stabletracker bench

clean:
	rm -rf $(VENV) build *.egg-info
