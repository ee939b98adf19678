# Set-up and everyday commands. `make run` and `make test` need only Python 3.11/3.12, make and a C compiler.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# DDS traffic stays on this machine's loopback; every ROS process gets its own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42
# The ROS wheels install share/ under the venv but do not set the ament prefix.
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp

SCENE ?= tank

.PHONY: venv run test bench clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip==26.3"
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

# The live node; extra ROS arguments in ROS_ARGS, e.g. ROS_ARGS="-p output_frame:=world".
run: $(STAMP)
	$(BIN)/sim_node --ros-args -p scene:=$(SCENE) $(ROS_ARGS)

test: $(STAMP)
	ROS_DOMAIN_ID=43 $(BIN)/python -m pytest -q $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/bench speed

clean:
	rm -rf $(VENV) build install log .pytest_cache
