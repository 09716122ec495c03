# Quick start: `make run` and `make test`. Both create .venv when missing and install
# the package with every extra into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.install-stamp
# Tiny matrices: one BLAS thread per process (threaded BLAS makes parallel runs crawl).
export OPENBLAS_NUM_THREADS := 1
export OMP_NUM_THREADS := 1

.PHONY: run test bench install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# three.js (npm package `three`, pinned in package-lock.json) is inlined into the 3-D
# pages; without npm they are skipped with a message naming `npm install three`.
$(STAMP): $(BIN)/python pyproject.toml package.json package-lock.json
	$(BIN)/python -m pip install --quiet -e ".[all]"
	if command -v npm >/dev/null 2>&1; then npm ci --no-audit --no-fund; \
	else echo "npm not found: the 3-D pages need three.js (npm install three)"; fi
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/torquemin reproduce --optimal

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

# The documentation site, offline, into site/: the figures first (made by the project's
# own plotting), then the strict build (a broken link or a vanished API name fails it).
.PHONY: docs
docs: $(STAMP)
	$(BIN)/python docs/make_figures.py --robots
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict

bench: $(STAMP)
	$(BIN)/python benchmarks/step_time.py

clean:
	rm -rf $(VENV) results node_modules
