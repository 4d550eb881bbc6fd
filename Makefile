# Set-up and everyday commands. `make repro` and `make test` each create .venv and install what they need.
VENV    ?= .venv
PYTHON  ?= python3
BIN     := $(CURDIR)/$(VENV)/bin
PROFILE ?= default
PORT    ?= 5000
SERVER_PORT ?= 5050
LOCK    := requirements.lock
export PATH := $(BIN):$(PATH)
export MLFLOW_DISABLE_TELEMETRY := true
export DO_NOT_TRACK := 1

.PHONY: install lock repro test test-fast lint bench docs ui server browser screenshots clean

# The resolved set is pinned in $(LOCK): installing it resolves nothing (`make lock` refreshes it).
$(VENV)/.installed: pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -r $(LOCK)
	$(BIN)/pip install -q --no-deps -e '.[dev,team]'
	touch $@

install: $(VENV)/.installed

# A fresh resolution of pyproject.toml's dependencies (dev and team extras included) in a scratch venv, frozen;
# torch keeps the release pyproject.toml pins (the CPU build's local "+cpu" tag is dropped).
lock:  ## refresh requirements.lock from pyproject.toml (after changing a dependency; a few minutes)
	rm -rf .lock-venv && $(PYTHON) -m venv .lock-venv
	.lock-venv/bin/pip install -q -e '.[dev,team]'
	{ echo "# make lock: pyproject.toml's dependencies (extras dev, team) resolved and frozen on $$(date -u +%F)"; \
	  .lock-venv/bin/pip freeze --exclude-editable | sed -E 's/^(torch==[0-9.]+)\+cpu$$/\1/'; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK) && rm -rf .lock-venv

# A profile holds for this one run: `reinvbc params --use` rewrites params.yaml and keeps yours byte for byte in
# .reinvbc/, and the trap puts it back however the run ends; a plain `make repro` takes back a profile a killed run
# left. REPRO_ARGS: extra `dvc repro` options (REPRO_ARGS=--dry prints what would run).
repro: install  ## run the whole pipeline (dvc repro) on PROFILE (default | tiny | paper), for this run only
	@if [ "$(PROFILE)" = "default" ]; then \
	  $(BIN)/reinvbc params --use default && $(BIN)/dvc repro $(REPRO_ARGS); else \
	  trap '$(BIN)/reinvbc params --use default || exit 2' EXIT; trap 'exit 130' INT TERM; \
	  $(BIN)/reinvbc params --use $(PROFILE) && $(BIN)/dvc repro $(REPRO_ARGS); fi

test: install browser  ## every test, the slow end-to-end ones included (the browser test needs chromium)
	$(BIN)/pytest -q

test-fast: install  ## skip the tests marked slow
	$(BIN)/pytest -q -m "not slow"

lint: install
	$(BIN)/ruff check pipeline tests bench

bench: install  ## benchmarks; figures go to bench/RESULTS.md by hand, with machine and date
	$(BIN)/python bench/sim_throughput.py
	$(BIN)/python bench/decode_throughput.py
	$(BIN)/python bench/model_rollout.py

docs: install  ## refresh the generated tables of README.md and docs/*.md, and the causal graph (after dvc repro)
	$(BIN)/reinvbc graph --out docs/causal_graph.png
	$(BIN)/reinvbc readme

ui: install  ## MLflow UI over this project's store on 127.0.0.1:5000 (PORT=...); prints the pages' addresses
	$(BIN)/reinvbc ui --root $(CURDIR) --port $(PORT)

server: install  ## a team's tracking server on this machine (PostgreSQL + mlflow server, 127.0.0.1:SERVER_PORT)
	$(BIN)/reinvbc server --port $(SERVER_PORT)

# Debian's chromium for the browser test (tests/ui) and `make screenshots`; Playwright drives it, its own
# browser downloads are never used.
browser:  ## install chromium (apt, as root) when it is missing
	@[ -x /usr/bin/chromium ] || \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -q && apt-get install -y -q chromium; else \
	  echo "make browser: chromium is missing; as root: apt-get install chromium (tests/ui is skipped without it)"; fi

screenshots: install browser  ## docs/ui_*.png from this project's store (after dvc repro)
	$(BIN)/python -m pipeline.screenshots --root $(CURDIR) --out docs

clean:
	rm -rf data/raw data/decoded data/dynamics data/policy data/eval metrics plots mlruns mlflow.db dvc.lock
