# Quick start: `make run` (set up, then the main job), `make test` (set up, then the tests).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= runs/main

.PHONY: setup run test bench clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install torch==2.13.0
	$(BIN)/pip install -e ".[dev]"

setup: $(BIN)/activate

run: setup
	$(BIN)/python -m benchmarks main --out $(OUT)

test: setup
	SDL_VIDEODRIVER=dummy MPLBACKEND=Agg $(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python -m benchmarks perf

clean:
	rm -rf $(VENV) runs
