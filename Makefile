# The two commands of README.md. Each creates .venv and installs what it needs by itself.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,plot]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m gcs_scripts demo --out out/demo

# The suite's files on TEST_WORKERS processes at once (pytest-xdist), each file on one of them.
TEST_WORKERS ?= 4

test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)
	$(PY) bench/core.py
	$(PY) bench/lockstep.py
	$(PY) bench/zenoh_cost.py
	$(PY) bench/montecarlo.py
	$(PY) bench/campaign.py
	$(PY) bench/closed_loop.py
	$(PY) bench/view_cost.py
	$(PY) bench/identify.py
	$(PY) bench/ardupilot.py
	$(PY) bench/faults.py
	$(PY) bench/fuzz.py
	$(PY) bench/fleet_core.py
	$(PY) bench/udp_floor.py
	$(PY) bench/swarm_link.py
	$(PY) bench/swarm_client.py
	$(PY) bench/fleet.py
	$(PY) bench/zenoh_fleet_cost.py
	$(PY) bench/interactions.py

clean:
	rm -rf $(VENV) out
