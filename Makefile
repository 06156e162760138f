# magfuse: `make demo` runs the simulated end-to-end demo, `make test` the tests.
# Both create the virtual environment .venv on first use.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out

# Real boards (docs/flashing.md): make flash PORT=/dev/ttyUSB0 ROLE=anchor ID=1 IMAGE=ESP32_GENERIC-...-v1.29.0.bin
# (MicroPython, then our firmware; the board's calib.json, model.mfq and settings are kept unless ERASE=1);
# make firmware PORT=... ROLE=... ID=... installs the firmware alone; make deploy the same on a running node.
PORT ?= /dev/ttyUSB0
ROLE ?= anchor
ID ?= 1
IMAGE ?=
CONFIG ?=
ERASE ?=
INSTALL_ARGS = --port $(PORT) --role $(ROLE) --id $(ID) $(if $(CONFIG),--config $(CONFIG))

.PHONY: setup setup-system test test-all demo demo-fleet models lint typecheck bench clean flash firmware deploy

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

# The system parts the serve tests and the fleet demo need (Debian's packages; as root, as CI runs):
# a Mosquitto broker (the tests start their own on a free loopback port) and Chromium (the live map's test).
setup-system:
	@if ! { command -v mosquitto || test -x /usr/sbin/mosquitto; } >/dev/null || ! command -v chromium >/dev/null; then \
		apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y mosquitto chromium; fi

test: setup
	$(BIN)/python -m pytest -q -m "not slow and not hardware"

test-all: setup
	$(BIN)/python -m pytest -q

demo: setup
	$(BIN)/magfuse sim render --scenario room --out $(OUT)/room
	$(BIN)/magfuse sim render --scenario lab --out $(OUT)/lab
	$(BIN)/magfuse demo --scenario lab --out $(OUT)/demo

# A simulated fleet through Mosquitto, the positioning service and the live map; a screenshot in $(OUT)/fleet.
demo-fleet: setup setup-system
	$(BIN)/magfuse serve fleet --scenario room --nodes 5 --out $(OUT)/fleet

# The reference models in models/ (bundle, int8 artifact, ONNX, card), rebuilt deterministically.
models: setup
	$(BIN)/python tools/build_models.py

lint: setup
	$(BIN)/ruff check host tests tools firmware
	$(BIN)/ruff format --check host tests tools
	$(BIN)/python tools/gen_wire_vectors.py --check
	$(BIN)/python tools/gen_mlpq_vectors.py --check
	$(BIN)/python tools/gen_locate_vectors.py --check
	$(BIN)/python tools/gen_track_vectors.py --check
	$(BIN)/python tools/gen_beacon_vectors.py --check

typecheck: setup
	$(BIN)/python -m pip install --quiet -U micropython-esp32-stubs --target typings --no-user
	$(BIN)/pyright
	$(BIN)/pyright -p pyrightconfig.host.json

flash: setup
	@test -n "$(IMAGE)" || { echo "make flash needs IMAGE=ESP32_GENERIC-<date>-v1.29.0.bin (docs/flashing.md)"; exit 2; }
	$(BIN)/magfuse board flash --port $(PORT) --image $(IMAGE) $(if $(ERASE),--erase)
	$(BIN)/magfuse board install $(INSTALL_ARGS)

firmware: setup
	$(BIN)/magfuse board install $(INSTALL_ARGS)

# A running node first leaves for the REPL when asked (the REPL command), so mpremote reaches it.
deploy: firmware

bench: setup
	$(BIN)/python tools/bench_sim_fidelity.py
	$(BIN)/python tools/bench_collect.py

clean:
	rm -rf $(OUT) build .pytest_cache
