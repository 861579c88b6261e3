# The two README commands: `make demo` (main job on built-in defaults) and `make test`.
# Each sets up .venv with the pinned dependencies of requirements.lock on first use.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-all lint bench mutation clean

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

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m ""

# Mutation testing of the core modules with mutmut (config: [tool.mutmut] in pyproject.toml);
# not part of `make test`. Prints the score per module (docs/testing.md).
mutation: $(STAMP)
	$(BIN)/python -m pip install --quiet mutmut==3.10.0
	rm -rf mutants
	$(BIN)/mutmut run --max-children 2 > mutants.log 2>&1 || { tail -20 mutants.log; exit 1; }
	$(BIN)/python benchmarks/mutation_score.py mutants

lint: $(STAMP)
	$(BIN)/ruff check stabletracker tests benchmarks

bench: $(STAMP)
	$(BIN)/stabletracker bench

clean:
	rm -rf $(VENV) build *.egg-info
