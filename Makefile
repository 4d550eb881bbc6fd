# Set-up and everyday commands. `make repro` and `make test` each create .venv and install what they need.
VENV    ?= .venv
PYTHON  ?= python3
BIN     := $(CURDIR)/$(VENV)/bin
PROFILE ?= default
export PATH := $(BIN):$(PATH)
export MLFLOW_DISABLE_TELEMETRY := true
export DO_NOT_TRACK := 1

.PHONY: install repro test test-fast lint bench docs ui clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

install: $(VENV)/.installed

repro: install  ## run the whole pipeline (dvc repro) on PROFILE (default | tiny | paper)
	@if [ "$(PROFILE)" != "default" ]; then $(BIN)/reinvbc params --profile $(PROFILE) --write params.yaml; fi
	$(BIN)/dvc repro

test: install  ## every test, the slow end-to-end ones included
	$(BIN)/pytest -q

test-fast: install  ## skip the tests marked slow
	$(BIN)/pytest -q -m "not slow"

lint: install
	$(BIN)/ruff check pipeline tests bench

bench: install  ## benchmarks; figures go to bench/RESULTS.md by hand, with machine and date
	$(BIN)/python bench/sim_throughput.py
	$(BIN)/python bench/decode_throughput.py
	$(BIN)/python bench/model_rollout.py

docs: install  ## regenerate the README's figures and generated tables (after dvc repro)
	$(BIN)/reinvbc graph --out docs/causal_graph.png
	$(BIN)/reinvbc readme

ui: install  ## MLflow UI on http://127.0.0.1:5000
	$(BIN)/mlflow ui --backend-store-uri sqlite:///$(CURDIR)/mlflow.db --host 127.0.0.1 --port 5000

clean:
	rm -rf data/raw data/decoded data/dynamics data/policy data/eval metrics plots mlruns mlflow.db dvc.lock
