# One-command set-up: every target bootstraps .venv (Python 3.12) from requirements.lock if needed.
# Where ROS 2 Jazzy is already sourced (ROS_DISTRO=jazzy), the venv sees the system ROS Python
# packages and the ros-* wheels of the lock are skipped.
SHELL := /bin/bash
VENV := $(abspath .venv)
PY := $(VENV)/bin/python
PKGS := wip_msgs_py wip_planner wip_tvlqr wip_wbc wip_sim_bridge
STAMP := $(VENV)/.installed
# the compiled whole-body tick (wip_wbc._kernel): a change of its sources rebuilds it (in
# wip_wbc/build/kernel, incrementally) when the venv is brought up to date
KERNEL_SRC := wip_wbc/CMakeLists.txt $(wildcard wip_wbc/src/*.cpp wip_wbc/src/*.hpp)

ifeq ($(ROS_DISTRO),jazzy)
  BASE_PY ?= $(shell command -v python3)
  VENV_FLAGS := --system-site-packages
  LOCK_FILTER := grep -vE '^ros-'
else
  BASE_PY ?= $(shell ls -d $$(pyenv root 2>/dev/null)/versions/3.12.*/bin/python3.12 2>/dev/null | tail -n1 || command -v python3.12)
  VENV_FLAGS :=
  LOCK_FILTER := cat
endif

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export AMENT_PREFIX_PATH := $(VENV)$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: venv test test-fast demo bench experiments lint lock clean

venv: $(STAMP)

$(STAMP): requirements.lock $(foreach p,$(PKGS),$(p)/setup.py $(p)/package.xml) $(KERNEL_SRC)
	@test -n "$(BASE_PY)" || { echo "Python 3.12 not found (pyenv or python3.12 on PATH)"; exit 1; }
	@$(BASE_PY) -c 'import sys; assert sys.version_info[:2] == (3, 12), sys.version' \
	  || { echo "$(BASE_PY) is not Python 3.12"; exit 1; }
	test -x $(PY) || $(BASE_PY) -m venv $(VENV_FLAGS) $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(LOCK_FILTER) requirements.lock | grep -vE '^\s*(#|$$)' > $(VENV)/lock.txt
	$(PY) -m pip install -q --no-deps -r $(VENV)/lock.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation $(foreach p,$(PKGS),-e ./$(p))
	touch $(STAMP)

# two processes: the tests that start no DDS, then those that do (the rclpy contexts, executors
# and participants the DDS tests leave in their process never share it with the cores' tests);
# both run whatever the first reports, and either failing fails the target
test: venv
	$(PY) -m pytest -q -m "not dds" tests; a=$$?; $(PY) -m pytest -q -m dds tests; b=$$?; \
	  exit $$(( a != 0 ? a : b ))

# the tests that start no DDS process (tests/conftest.py fails one that does without the marker)
# and are not marked slow (the colcon build, the longest closed-loop scenarios)
test-fast: venv
	$(PY) -m pytest -q -m "not dds and not slow" tests

demo: venv
	$(PY) -m wip_sim_bridge.demo

bench: venv
	@mkdir -p runs
	$(PY) bench/run.py

experiments: venv
	$(PY) -m wip_sim_bridge.experiments

# ruff, then mypy on the cores (scope and settings: pyproject.toml's [tool.mypy])
lint: venv
	$(PY) -m ruff check . && $(PY) -m ruff format --check . && $(PY) -m mypy

lock: venv
	{ head -n3 requirements.lock; $(PY) -m pip freeze --exclude-editable | sort -f; } > requirements.lock.new
	mv requirements.lock.new requirements.lock

clean:
	rm -rf $(VENV) build install log wip_wbc/build wip_wbc/wip_wbc/_kernel.*.so
