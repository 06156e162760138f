# magfuse: `make demo` runs the simulated end-to-end demo, `make test` the tests.
# Both create the virtual environment .venv on first use.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: setup test demo lint bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

test: setup
	$(BIN)/python -m pytest -q

demo: setup
	$(BIN)/magfuse sim render --scenario room --out $(OUT)/room
	$(BIN)/magfuse sim render --scenario lab --out $(OUT)/lab

lint: setup
	$(BIN)/ruff check host tests tools
	$(BIN)/ruff format --check host tests tools

bench: setup
	$(BIN)/python tools/bench_sim_fidelity.py

clean:
	rm -rf $(OUT) build .pytest_cache
