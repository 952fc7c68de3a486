# One entry point for everything: `make demo` and `make test` set up .venv themselves.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := ros_ws/src/tp_gmm_core ros_ws/src/tp_gmm_nodes ros_ws/src/wam_sim_bridge
PKG_FILES := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)
# ament_index lookups (share/<pkg>) need a prefix; the venv is the prefix of the pip-installed ROS.
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
# Keep ROS logs out of ~/.ros.
export ROS_LOG_DIR ?= $(CURDIR)/.venv/ros_log
PYTEST_ARGS ?=

.PHONY: help venv test test-fast demo bench-core bench-paper build clean

help:
	@echo "make demo        set up .venv (if missing) and run the main job"
	@echo "make test        set up .venv (if missing) and run the whole test suite"
	@echo "make bench-core  core library benchmark (EM, Eq. 5 products, GMR)"
	@echo "make bench-paper reproduce the paper's Fig. 5 comparison into results/"
	@echo "make build       colcon build of ros_ws (install/ under ros_ws/)"

venv: $(STAMP)

$(STAMP): requirements.txt $(PKG_FILES)
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 10), "Python >= 3.10 is needed, found " + sys.version' 
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e $(p))
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

demo: $(STAMP)
	$(PY) -m tp_gmm_core.examples.dough_rolling

bench-core: $(STAMP)
	$(VENV)/bin/tp-gmm-bench-core

bench-paper: $(STAMP)
	$(VENV)/bin/tp-gmm-bench-paper

build: $(STAMP)
	cd ros_ws && source ../$(VENV)/bin/activate && colcon build

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log .pytest_cache
