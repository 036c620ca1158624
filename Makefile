# The README's two commands: `make run` and `make test`. Everything else is a helper of theirs.
#
# Installs come from the committed locks (requirements*.lock: every package at an exact version,
# with hashes), never from what the registry serves that day; pyproject.toml keeps the ranges
# that are tested. `make lock` refreshes the locks, `make test-latest` tries the newest releases
# that pyproject.toml allows in a separate venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEVSTAMP := $(VENV)/.installed-dev
NODESTAMP := node_modules/.installed
LOCK     := requirements.lock
DEVLOCK  := requirements-dev.lock
LATEST   := .venv-latest
# uv resolves the locks (make lock only; installing needs nothing but pip).
UV_VERSION := 0.13.15
# The tests that say whether a newer dependency still gives a correct world (make test-latest).
DRIFT_TESTS := tests/test_world.py tests/test_world_batch.py tests/test_closed_loop.py tests/test_golden_traces.py tests/test_sim.py

.PHONY: run test install install-dev compiled lock test-latest check-python clean

# Refused in one line: the locks are resolved for these Pythons only.
check-python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found: install Python 3.11 to 3.13, or run make PYTHON=/path/to/python3.12" >&2; exit 1; }
	@$(PYTHON) -c 'import sys; v = sys.version_info[:2]; ok = (3, 11) <= v <= (3, 13); ok or print("make: lcn-swarm supports Python 3.11 to 3.13 and $(PYTHON) is %d.%d: install one of those and run make PYTHON=python3.12 (for example)" % v, file=sys.stderr); sys.exit(0 if ok else 1)'

$(BIN)/python: | check-python
	$(PYTHON) -m venv $(VENV)

# Exactly the lock: --require-hashes pins every file, --no-deps adds nothing it does not name,
# and lcn-swarm itself is built with the lock's setuptools (no build isolation, no download).
$(STAMP): $(BIN)/python $(LOCK) pyproject.toml
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	@touch $@

$(DEVSTAMP): $(STAMP) $(DEVLOCK)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r $(DEVLOCK)
	$(BIN)/python -m pip check
	@touch $@

# Real MicroPython (WebAssembly) for the firmware tests, pinned by package-lock.json.
$(NODESTAMP): package.json package-lock.json
	@command -v npm >/dev/null || { echo "make test: npm (Node.js 18+) is needed to run the firmware under MicroPython" >&2; exit 1; }
	npm ci --no-audit --no-fund --loglevel=error
	@touch $@

install: $(STAMP)
install-dev: $(DEVSTAMP) $(NODESTAMP)

## make run: create .venv if missing, install the lock, run the default scenario (writes runs/hrsf-hardcoded-0/)
run: $(STAMP)
	$(BIN)/lcn run

## make compiled: the firmware, with the host modules of simhost/firmware_path.HOST_MODULES (the
# simulator's HAL, field, sensors, metrics, neighbour search), compiled by mypyc into build/compiled/
# (the host's fast path; README)
# Exit 3 = no C compiler or headers here: a note, and the firmware runs interpreted; in CI
# (CI set) that is a failure, since the compiled path must be tested there.
compiled: $(DEVSTAMP)
	@LCN_FIRMWARE=interpreted $(BIN)/python -m tools.compiled; rc=$$?; \
	if [ $$rc -eq 3 ] && [ -z "$$CI" ]; then exit 0; fi; exit $$rc

## make test: install the lock (tests included), build the compiled firmware, run the whole suite
# (tests/test_compiled.py runs the golden traces, closed-loop and replay tests in the other path)
test: $(DEVSTAMP) $(NODESTAMP) compiled
	@$(BIN)/python -m pytest; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests: that is a failure" >&2; exit 1; fi; \
	exit $$rc

## make lock: re-resolve requirements*.lock from pyproject.toml (newest allowed releases, all platforms)
lock: $(BIN)/python
	$(BIN)/python -m pip install --quiet "uv==$(UV_VERSION)"
	$(BIN)/uv pip compile --quiet pyproject.toml requirements/build.in requirements/choices.in --extra rl --universal --fork-strategy fewest \
	  --python-version 3.11 --generate-hashes --no-header -o $(LOCK)
	$(BIN)/uv pip compile --quiet pyproject.toml requirements/build.in requirements/choices.in --extra dev \
	  --universal --fork-strategy fewest --python-version 3.11 --generate-hashes --no-header -c $(LOCK) -o $(DEVLOCK)
	@echo "make lock: wrote $(LOCK) and $(DEVLOCK); run make test, and commit them if it passes"

## make test-latest: the newest releases pyproject.toml allows, in $(LATEST), against the world tests
test-latest: $(NODESTAMP) | check-python
	@test -x $(LATEST)/bin/python || $(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e '.[dev]'
	@$(LATEST)/bin/python -m tools.lockdiff $(DEVLOCK)
	$(LATEST)/bin/python -m pytest -p no:cacheprovider $(DRIFT_TESTS)

clean:
	rm -rf $(VENV) $(LATEST) runs build *.egg-info node_modules
