# Quick start: `make run` (set up, then the main job), `make check` (the tests but the slow ones),
# `make test` (the whole suite, as CI runs it).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= runs/main
# The one torch pin: the version the shipped checkpoints were trained with (their `torch_version`).
TORCH := torch==2.13.0
CCVENV ?= ccvenv
BMVENV ?= .venv-benchmarl
PYTEST := SDL_VIDEODRIVER=dummy MPLBACKEND=Agg $(BIN)/python -m pytest -q -n auto --dist loadfile

.PHONY: setup run check test test-benchmarl bench ccvenv clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install "$(TORCH)" -e ".[dev]"

setup: $(BIN)/activate

run: setup
	$(BIN)/python -m benchmarks main --out $(OUT)

check: setup
	$(PYTEST) -m "not slow"

test: setup
	$(PYTEST)

# BenchMARL needs torchrl < 0.12, so it gets a venv of its own (docs/marl.md): the third-party
# recipe tests run there against BenchMARL and torchrl 0.11.
$(BMVENV)/bin/activate:
	$(PYTHON) -m venv $(BMVENV)
	$(BMVENV)/bin/pip install --upgrade pip
	$(BMVENV)/bin/pip install "$(TORCH)" -e ".[benchmarl,render]" pytest

test-benchmarl: $(BMVENV)/bin/activate
	SDL_VIDEODRIVER=dummy MPLBACKEND=Agg $(BMVENV)/bin/python -m pytest -q tests/benchmarks/test_marl_recipes.py

bench: setup
	$(BIN)/python -m benchmarks perf

# CoverageControl 1.3.1's own environment, for `benchmarks perf --coveragecontrol-python $(CCVENV)/bin/python`.
ccvenv:
	$(PYTHON) -m venv $(CCVENV)
	$(CCVENV)/bin/pip install "$(TORCH)" torch_geometric coverage-control==1.3.1

clean:
	rm -rf $(VENV) $(BMVENV) runs
