# boiler_ctrl: every target installs what it needs first (tools/setup.sh is idempotent).
# DDS discovery never leaves this machine, and each run takes a ROS domain of its own.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell echo $$(( $$$$ % 100 + 1 )))
VENV := .venv
PY := $(VENV)/bin/python
CORE := boiler_ctrl

.PHONY: setup test lint unit demo bench clean sample extras

setup:
	@bash tools/setup.sh

lint: setup
	$(VENV)/bin/ruff check $(CORE) test tools
	$(VENV)/bin/ruff format --check $(CORE) test tools
	$(VENV)/bin/mypy $(CORE)

unit: setup
	$(PY) -m pytest -q --durations=25 test

test: lint unit

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache build *.egg-info

# The committed sample in bags/: 3 plant days of the twin under base control (seed 1).
sample: setup
	rm -rf bags/twin_3d bags/twin_3d.csv
	$(VENV)/bin/boiler-ctrl simulate --days 3 --seed 1 --out bags/twin_3d --csv bags/twin_3d.csv

# The main job: set up, simulate 65 days of history, train, run the graph closed loop for 14 plant
# days on the twin, record it and print baseline against controlled KPIs (runs/demo/).
demo: setup
	$(VENV)/bin/boiler-ctrl demo --out runs/demo

# Optional extras (the RNN and LSTM rows of the prediction benchmark need torch, CPU build).
extras: setup
	$(PY) -m pip install --quiet -r requirements-extras.txt
