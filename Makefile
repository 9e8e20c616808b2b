# Quick start: `make run` (set up, then the main job), `make check` (the tests but the slow ones),
# `make test` (the whole suite, as CI runs it).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= runs/main
# The one torch pin: the version the shipped checkpoints were trained with (their `torch_version`).
TORCH := torch==2.13.0
CCVENV ?= ccvenv
PYTEST := SDL_VIDEODRIVER=dummy MPLBACKEND=Agg $(BIN)/python -m pytest -q -n auto --dist loadfile

.PHONY: setup run check test bench ccvenv print-torch clean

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

bench: setup
	$(BIN)/python -m benchmarks perf

# CoverageControl 1.3.1's own environment, for `benchmarks perf --coveragecontrol-python $(CCVENV)/bin/python`.
ccvenv:
	$(PYTHON) -m venv $(CCVENV)
	$(CCVENV)/bin/pip install "$(TORCH)" torch_geometric coverage-control==1.3.1

# The torch pin, for a venv of its own (docs/marl.md's BenchMARL venv).
print-torch:
	@echo "$(TORCH)"

clean:
	rm -rf $(VENV) runs
