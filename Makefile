# Every target creates/refreshes .venv first (torch pinned to the CPU 2.13.0 wheel by constraints.txt).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint diagrams lcmtypes clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/coopft simulate --out out/demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_plant.py
	$(BIN)/python benchmarks/bench_control.py
	$(BIN)/python benchmarks/bench_fdi.py
	$(BIN)/python benchmarks/bench_lcm.py
	$(BIN)/python benchmarks/bench_campaign.py
	$(BIN)/python benchmarks/bench_dispatch.py
	$(BIN)/python benchmarks/bench_replay.py
	$(BIN)/python benchmarks/bench_breakdown.py
	$(BIN)/python benchmarks/bench_floor.py
	$(BIN)/python benchmarks/bench_realism.py
	$(BIN)/python benchmarks/bench_reuse.py ideal 2
	$(BIN)/python benchmarks/bench_speed.py
	$(BIN)/python benchmarks/bench_run_phases.py

# The committed rendering of the default scenario's diagram (tests/test_cli.py checks it is current).
diagrams: $(STAMP)
	$(BIN)/coopft diagram --out diagrams

# The Python classes of the servo-board LCM messages (tests/test_hardware_messages.py checks they are current).
lcmtypes: $(STAMP)
	$(BIN)/lcm-gen -p lcmtypes/*.lcm --ppath coopft_drake/hardware/lcmtypes

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

clean:
	rm -rf out .pytest_cache
