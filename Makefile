# `make serve` and `make test` each bootstrap .venv on first use (`make lint` and `make test`
# also node_modules/, for Prettier).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-dev
NODE_STAMP := node_modules/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: serve test test-interop test-faults lint bench figures clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

$(NODE_STAMP): package.json package-lock.json
	npm ci --no-audit --no-fund
	touch $(NODE_STAMP)

serve: $(STAMP) $(NODE_STAMP)
	$(BIN)/coachlab serve

test: lint
	$(BIN)/pytest -q -n 2

# The imitation adapter (interop/) in a second virtualenv: imitation 1.0.1 pins gymnasium
# ~0.29, which ours cannot share. torch first, pinned, so pip takes the local CPU wheel
# (a looser pin downloads a multi-GB CUDA build); then the tests marked `interop`, which
# `make test` leaves out.
INTEROP_VENV := build/venv-interop
INTEROP_STAMP := $(INTEROP_VENV)/.installed

$(INTEROP_STAMP):
	test -x $(INTEROP_VENV)/bin/python || $(PY) -m venv $(INTEROP_VENV)
	$(INTEROP_VENV)/bin/pip install --quiet torch==2.13.0
	$(INTEROP_VENV)/bin/pip install --quiet imitation==1.0.1 pyarrow
	touch $(INTEROP_STAMP)

test-interop: $(STAMP) $(INTEROP_STAMP)
	COACHLAB_INTEROP_PYTHON=$(INTEROP_VENV)/bin/python $(BIN)/pytest -q -m interop tests/interop

# The repeated kill -9 test at full count (12 kills) on SQLite and PostgreSQL, and the
# Schemathesis run with more examples; `make test` runs 4 kills on SQLite.
test-faults: $(STAMP)
	COACHLAB_FAULT_KILLS=12 COACHLAB_FAULT_BACKENDS=sqlite,postgres \
	  $(BIN)/pytest -q -s tests/system/test_faults.py
	COACHLAB_FUZZ_EXAMPLES=100 $(BIN)/pytest -q tests/system/test_fuzz.py

# Python style and types, dead code ([tool.vulture] in pyproject.toml), web page format.
lint: $(STAMP) $(NODE_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/vulture
	npx prettier --check web

# The benchmarks in bench/ (not installed: `coachlab bench` finds them next to core/ in
# this checkout, which the editable install above points at).
bench: $(STAMP) $(NODE_STAMP)
	mkdir -p results
	$(BIN)/coachlab bench sim --out results/bench_sim.json
	$(BIN)/coachlab bench render --out results/bench_render.json
	$(BIN)/coachlab bench page --out results/bench_page.json

figures: $(STAMP)
	$(BIN)/coachlab experiment fig6 --out results/fig6

clean:
	rm -rf $(VENV) $(INTEROP_VENV) node_modules results .pytest_cache .mypy_cache .ruff_cache

# The compose stack for real (deploy/test_compose.py): the images built from Debian's
# packages and a wheelhouse, the stack on 127.0.0.1, a study through it, a restart and a
# scale-out; starts a Docker engine if none answers (root). docs/deploy.md.
.PHONY: test-compose
test-compose: $(STAMP) $(NODE_STAMP)
	$(BIN)/python deploy/test_compose.py
