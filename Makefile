# Entry points: `make run` (default scenario through the node graph) and `make test`.
# The first use creates .venv from the pinned lock file; later uses reuse it.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
PACKAGES := src/hybrid_common src/arm_sim src/wall_sensor src/hybrid_leader src/hybrid_follower src/hybrid_bringup src/hybrid_analysis
SCENARIO ?= circle_step
MODE ?=
ARGS ?=

# Keep ROS 2 traffic on this host; every recipe gets its own domain unless the caller set one.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export MPLBACKEND ?= Agg

.PHONY: venv run test lint report bench compare readme clean-venv browser

venv: $(STAMP)

$(STAMP): requirements.lock requirements.txt $(addsuffix /setup.py,$(PACKAGES))
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock  # everything, tools included (setuptools < 80 for colcon)
	$(PY) -m pip install --quiet --no-deps $(addprefix -e ,$(PACKAGES))
	$(PY) -c "import rclpy, pinocchio, rosbags, numpy, mypy, colcon_core, mujoco, dask, distributed; print('venv ready: pinocchio', pinocchio.__version__)"
	touch $(STAMP)

run: $(STAMP)
	$(PY) scripts/run_all.py --scenario $(SCENARIO) $(if $(MODE),--mode $(MODE)) $(ARGS)

test: $(STAMP)
	$(PY) -m pytest -q test

report: $(STAMP)
	$(PY) scripts/run_all.py --all

compare: $(STAMP)
	$(PY) scripts/compare.py

bench: $(STAMP)
	$(PY) scripts/bench.py --json runs/bench.json

# README tables from run outputs: runs/all/summary.json (run_all.py --all --mode headless --out runs/all)
# and runs/bench.json (make bench); a missing one leaves its tables as they are.
readme: $(STAMP)
	$(PY) scripts/readme_tables.py

# Every check runs (one report of everything); the target fails if any of them failed.
lint: $(STAMP)
	@status=0; \
	echo '$$ ruff check src scripts test'; $(VENV)/bin/ruff check src scripts test || status=1; \
	echo '$$ ruff format --check src scripts test'; $(VENV)/bin/ruff format --check src scripts test || status=1; \
	echo '$$ mypy (mypy.ini: the seven packages under src/)'; $(PY) -m mypy --config-file mypy.ini || status=1; \
	exit $$status

# Debian's Chromium for the browser-view screenshot test (test/test_viewer.py skips it without one); as root.
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	if [ "$$(id -u)" = 0 ]; then apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; \
	else echo 'chromium is missing (as root: apt-get install chromium): the screenshot test will be skipped'; fi; }

clean-venv:
	rm -rf $(VENV)
