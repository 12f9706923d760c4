# dp_walker: the two commands of the quick start are `make demo` and `make test`.
# Each creates .venv from the pinned requirements when it is missing or stale.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# ament_index lookups (message definitions, `ros2 run`-style resolution) need this.
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_LOG_DIR ?= $(CURDIR)/log/ros
export MPLBACKEND := Agg

.PHONY: venv test test-slow test-all demo bench bench-compare soak policies figures robustness sweep clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt setup.py package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements-dev.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
	@# setup.cfg puts scripts in lib/dp_walker (the `ros2 run` layout); link them into bin/ too
	for e in $(VENV)/lib/dp_walker/*; do ln -sf ../lib/dp_walker/$$(basename $$e) $(VENV)/bin/; done
	touch $(STAMP)

# The suite in two tiers (test/conftest.py): `make test` runs every test not marked `slow`, within
# 10 minutes on 2 cores; `make test-slow` runs the slow end-to-end ones (each walker's robustness
# report, sweep and walks over ROS); CI (.ci/run) runs both, `make test-all` is everything in one run.
# Serial by default.  TEST_WORKERS=2 runs two pytest-xdist workers: the tests that start ROS
# processes form one group (their modules' `pytestmark` holds `pytest.mark.xdist_group("ros")`) and
# run one at a time on one worker, the offline modules on the other, but with both cores busy the
# ROS tests' probes can fall behind the 1 kHz hip_state (one fresh-clone run of two timed out
# waiting for it), so it is not the default.
TEST_WORKERS ?= 0
PYTEST := $(PY) -m pytest -q --strict-markers -n $(TEST_WORKERS) --dist loadgroup
test: $(STAMP)
	$(PYTEST) -m "not slow" test

test-slow: $(STAMP)
	$(PYTEST) -m slow test

test-all: $(STAMP)
	$(PYTEST) test

demo: $(STAMP)
	$(VENV)/bin/walker_demo

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

# the benchmarks of this tree beside those of revision BASE, run alternately in one run
BASE ?= HEAD
bench-compare: $(STAMP)
	$(PY) benchmarks/compare_revisions.py --base $(BASE)

# 30 minutes of recorded lockstep walking with random speed commands (not part of bench)
soak: $(STAMP)
	$(PY) benchmarks/bench_soak.py --minutes 30

policies: $(STAMP)
	$(VENV)/bin/walker_dp solve --model planar --out policies/planar
	$(VENV)/bin/walker_dp solve --model planar --terrain-amplitude 0.025 --terrain-samples 9 --out policies/planar_terrain
	$(VENV)/bin/walker_dp solve-stand --out policies/planar_stand
	$(VENV)/bin/walker_dp solve --model torso --out policies/torso --vertical-out policies/torso_vertical
	$(VENV)/bin/walker_dp solve-stand --model torso --out policies/torso_stand
	nice -n 10 $(VENV)/bin/walker_dp solve --model roll --out policies/roll
	nice -n 10 $(VENV)/bin/walker_dp solve --model leg_mass --out policies/leg_mass

# the robustness reports (about 2.5, 12 and 6.5 min on 2 cores; leg_mass 3.5 min of CPU, 13 min wall on a
# loaded machine; the flat and terrain-aware planar sets side by side about 5.5 min)
robustness: $(STAMP)
	nice -n 10 $(VENV)/bin/walker_dp robustness --model planar --out docs/robustness.md
	nice -n 10 $(VENV)/bin/walker_dp robustness --model torso --out docs/robustness_torso.md
	nice -n 10 $(VENV)/bin/walker_dp robustness --model roll --out docs/robustness_roll.md
	nice -n 10 $(VENV)/bin/walker_dp robustness --model leg_mass --out docs/robustness_leg_mass.md
	nice -n 10 $(VENV)/bin/walker_dp robustness --model planar --controllers dp --policies policies/planar --compare-policies policies/planar_terrain

# the cost-weight sweep behind docs/sweep.md (147 cells, 40 min with one worker on a busy 2-core machine; rerun to resume)
sweep: $(STAMP)
	nice -n 10 $(VENV)/bin/walker_dp sweep --model planar --spec sweeps/paper_weights.yaml --out out/sweep_paper_weights
	$(VENV)/bin/walker_dp sweep-report out/sweep_paper_weights

figures: $(STAMP)
	$(VENV)/bin/walker_dp plot --model planar --out docs/figures
	$(VENV)/bin/walker_dp plot --model torso --out docs/figures
	$(VENV)/bin/walker_dp plot --model roll --out docs/figures
	$(VENV)/bin/walker_dp plot --model leg_mass --out docs/figures
	$(VENV)/bin/walker_dp terrain-design --policies policies/planar --compare-policies policies/planar_terrain --speed 0.855 --seeds 10 --steps 100 --out docs/terrain_design.md

clean:
	rm -rf build install log .pytest_cache
