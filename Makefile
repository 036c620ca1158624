# The README's two commands: `make run` and `make test`. Everything else is a helper of theirs.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEVSTAMP := $(VENV)/.installed-dev
NODESTAMP := node_modules/.installed

.PHONY: run test install install-dev clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e .
	@touch $@

$(DEVSTAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $@

# Real MicroPython (WebAssembly) for the firmware tests, pinned by package-lock.json.
$(NODESTAMP): package.json package-lock.json
	@command -v npm >/dev/null || { echo "make test: npm (Node.js 18+) is needed to run the firmware under MicroPython" >&2; exit 1; }
	npm ci --no-audit --no-fund --loglevel=error
	@touch $@

install: $(STAMP)
install-dev: $(DEVSTAMP) $(NODESTAMP)

## make run: create .venv if missing, install, run the default scenario (writes runs/hrsf-hardcoded-0/)
run: $(STAMP)
	$(BIN)/lcn run

## make test: install what the tests need and run the whole suite
test: $(DEVSTAMP) $(NODESTAMP)
	@$(BIN)/python -m pytest; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests: that is a failure" >&2; exit 1; fi; \
	exit $$rc

clean:
	rm -rf $(VENV) runs build *.egg-info node_modules
