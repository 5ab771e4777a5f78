# Every target bootstraps .venv first (fast no-op when nothing changed).
VENV := .venv
BIN := $(VENV)/bin
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)

.PHONY: setup demo demo-vdp demo-engine test test-fast lint bench clean
setup:
	@tools/bootstrap.sh

# The crawler over DDS (simulator, readout, task and gait node as separate processes): the
# paper's training, then the gait from total rest, recorded to MCAP (the previous demo's bag
# is replaced), figures from the bag.
demo: setup
	rm -rf out/demo/crawl.mcap
	$(BIN)/origami-rc bringup crawl --record out/demo/crawl.mcap --out-dir out/demo --json out/demo/bringup.json
	$(BIN)/origami-rc bag animate out/demo/crawl.mcap --out out/demo/crawl.gif

# The Van der Pol task over DDS: simulator, readout and task node as separate processes.
demo-vdp: setup
	$(BIN)/origami-rc bringup van_der_pol --out-dir out/demo-vdp --json out/demo-vdp/bringup.json

# The dynamics engine alone: 10 s of the 9x9 base design driven by the emulation input.
demo-engine: setup
	$(BIN)/origami-rc simulate --duration 10 --input emulation --out-dir out/demo-engine --json out/demo-engine/simulate.json

# Two pytest-xdist workers: every DDS test on one of them, one after another (test/conftest.py),
# the pure-logic tests on the other.
test: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=40 test

# The pure tier: no DDS, nothing marked slow (physics, reservoir, tasks, bags, layout); under
# a minute on 2 cores.
test-fast: setup
	$(BIN)/python -m pytest -q -n 2 -m "not dds and not slow" test

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/python bench/bench_engine.py --out docs/bench_engine.json

clean:
	rm -rf out build install log
