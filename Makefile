# Set-up and everyday commands. `make run` and `make test` need only Python 3.11/3.12, make and a C compiler.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
# The lock tool; `make lock` puts it in the venv, outside both locks.
UV_VERSION := 0.13.15
UV := $(BIN)/uv
# One lock for every platform and for Python 3.11 and later (3.12 included), preferring the pins
# already in the output file unless UPGRADE="--upgrade" (or "--upgrade-package NAME") is given.
LOCK := $(UV) pip compile --quiet --universal --python-version 3.11 --custom-compile-command "make lock" $(UPGRADE)

# DDS traffic stays on this machine's loopback; every ROS process gets its own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42
# The ROS wheels install share/ under the venv but do not set the ament prefix.
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp

SCENE ?= tank

.PHONY: venv system run test bench lock clean

venv: $(STAMP)

# Run time: requirements.txt, locked from requirements.in.
$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip==26.3"
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

# Tests, colcon and the benchmark plots: requirements-dev.txt, locked from requirements-dev.in.
$(DEV_STAMP): $(STAMP) requirements-dev.txt
	$(BIN)/python -m pip install --quiet -r requirements.txt -r requirements-dev.txt
	touch $(DEV_STAMP)

# What the tests need from Debian: Chromium for the viewer's browser test, POV-Ray for the render
# test. Installed with apt-get (as root, or through sudo) when either is missing.
DEBIAN_PACKAGES := chromium povray
system:
	@missing=""; command -v chromium >/dev/null || missing="$$missing chromium"; \
	command -v povray >/dev/null || missing="$$missing povray"; \
	if [ -n "$$missing" ]; then \
	  if ! command -v apt-get >/dev/null; then \
	    echo "make test needs the Debian packages:$$missing (no apt-get here: install them by hand)"; exit 1; fi; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; elif command -v sudo >/dev/null; then SUDO=sudo; else \
	    echo "make test needs the Debian packages:$$missing; run as root or install sudo"; exit 1; fi; \
	  echo "installing$$missing with apt-get"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null; \
	fi

$(UV):
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet "uv==$(UV_VERSION)"

# Regenerates both locks from their .in files (run-time first: the dev lock is constrained to it).
lock: $(UV)
	$(LOCK) requirements.in -o requirements.txt
	$(LOCK) requirements-dev.in -o requirements-dev.txt

# The live node and its web viewer (http://127.0.0.1:$(VIEW_PORT)); extra ROS arguments in
# ROS_ARGS, e.g. ROS_ARGS="-p output_frame:=world"; VIEW=false starts the node alone.
VIEW ?= true
VIEW_PORT ?= 8080
run: $(STAMP)
	@if [ "$(VIEW)" = true ]; then \
	  $(BIN)/view --port $(VIEW_PORT) & viewer=$$!; \
	  trap 'kill $$viewer 2>/dev/null; wait $$viewer 2>/dev/null' EXIT; \
	fi; \
	echo "$(BIN)/sim_node --ros-args -p scene:=$(SCENE) $(ROS_ARGS)"; \
	$(BIN)/sim_node --ros-args -p scene:=$(SCENE) $(ROS_ARGS)

test: $(DEV_STAMP) system
	ROS_DOMAIN_ID=43 $(BIN)/python -m pytest -q $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/bench speed

clean:
	rm -rf $(VENV) build install log .pytest_cache
