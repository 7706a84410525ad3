# Fresh machine: `make demo` or `make test`; both create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast test-busy lint bench install clean base-image image

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/coopsearch demo

# The whole suite: unit, in-memory missions and real processes over Zenoh.
test: $(STAMP)
	$(BIN)/python -m pytest

# No real processes: unit tests and in-memory missions, a tenth of each property test's examples,
# on both cores.
test-fast: $(STAMP)
	COOPSEARCH_TEST_SCALE=0.1 $(BIN)/python -m pytest -m "unit or memory" -n 2

# The real-process security tests and the hand-started teams, BUSY_RUNS times in a row (stopping
# at the first failure), with two busy loops competing for the cores.
BUSY_RUNS ?= 20
BUSY_TESTS ?= -m processes tests/security tests/coordinator/test_hand_started.py
test-busy: $(STAMP)
	@set -e; for c in 1 2; do (while :; do :; done) & echo $$! >> .busy.pids; done; \
	trap 'kill $$(cat .busy.pids) 2>/dev/null; rm -f .busy.pids' EXIT; \
	for i in $$(seq $(BUSY_RUNS)); do echo "== run $$i of $(BUSY_RUNS)"; \
		$(BIN)/python -m pytest -q -x $(BUSY_TESTS); done

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m bench

# Containers. `make image` builds coopsearch:VERSION and coopsearch:latest offline from a wheelhouse
# of this tree (skipped when nothing changed); without a registry, build the base from Debian's
# packages first: `make base-image image BASE_IMAGE=coopsearch-base:bookworm`.
BASE_IMAGE ?= python:3.11-slim

base-image:
	bash deploy/image/base-image.sh

image: $(STAMP)
	$(BIN)/python deploy/image/build.py --base-image $(BASE_IMAGE)

clean:
	rm -rf $(VENV) build *.egg-info
