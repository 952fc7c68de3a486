# One entry point for everything: `make demo` and `make test` set up .venv themselves.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := ros_ws/src/tp_gmm_core ros_ws/src/tp_gmm_runtime ros_ws/src/tp_gmm_nodes ros_ws/src/wam_sim_bridge ros_ws/src/tp_gmm_examples
PKG_FILES := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)
# ament_index lookups (share/<pkg>) need a prefix; the venv is the prefix of the pip-installed ROS.
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
# Keep ROS logs out of ~/.ros.
export ROS_LOG_DIR ?= $(CURDIR)/.venv/ros_log
# One BLAS thread: the suite's matrices are small, and on a loaded 2-core host OpenBLAS's
# worker threads spin for each of them (an LQT plan's banded solve: 0.7 ms with one thread,
# 200 ms and more with two beside busy processes).
export OPENBLAS_NUM_THREADS ?= 1
PYTEST_ARGS ?=
# Second venv with Ubuntu 24.04's library versions (requirements-noble.txt), for make test-noble.
NOBLE_VENV := .venv-noble
NOBLE_PY := $(NOBLE_VENV)/bin/python
NOBLE_STAMP := $(NOBLE_VENV)/.installed

.PHONY: help venv venv-noble lint test test-noble test-faults demo example-place train reproduce bench-core bench-paper bench-place bench-selection bench-steering bench-sim bench-impedance bench-detector bench-reproducer build clean

# Shipped demonstrations (recorded by `make demo` itself) and the model `make train` makes from them.
BAGS ?= bags/sample
MODEL ?= models/sample_model.npz
# e.g. make demo DEMO_ARGS=--gui
DEMO_ARGS ?=
# e.g. make example-place EXAMPLE_ARGS='--demos 8' (--driver standin: no simulator)
EXAMPLE_ARGS ?=
# e.g. make bench-reproducer BENCH_ARGS='--rate 100 --seconds 20 --load 2 --realtime 50'
BENCH_ARGS ?=

help:
	@echo "make demo             set up .venv (if missing) and run the main job (DEMO_ARGS=--gui for the PyBullet window)"
	@echo "make test             set up .venv (if missing) and run the whole test suite"
	@echo "make test-faults      only the fault, bad-input and load suite"
	@echo "make example-place    the worked example: the place task taught, trained, reproduced on the simulated WAM (EXAMPLE_ARGS=...)"
	@echo "make lint             ruff check of the repository (part of make test)"
	@echo "make test-noble       the whole suite with Ubuntu 24.04's numpy, scipy, OpenCV, matplotlib (.venv-noble)"
	@echo "make train            train a model from the shipped bags (BAGS=$(BAGS)) into MODEL=$(MODEL)"
	@echo "make reproduce        reproduce in the simulator with MODEL (trained first if missing)"
	@echo "make bench-core       core library benchmark (EM, Eq. 5 products, GMR)"
	@echo "make bench-paper      the paper's Fig. 5 comparison into results/"
	@echo "make bench-place      learned orientation on the three-frame approach-and-place task into results/"
	@echo "make bench-selection  choosing K: n_jobs speed-up, a Dask cluster, k folds, pose CV vs resampling (results/)"
	@echo "make bench-steering   via-points, keep-out regions and a new demonstration on the place task into results/"
	@echo "make bench-sim        real-time factor of the simulator, with and without the camera"
	@echo "make bench-impedance  measured stiffness, damping ratio, null space, tilts of the simulated WAM into results/"
	@echo "make bench-detector   dough detection accuracy and time per frame"
	@echo "make bench-reproducer frame-to-products latency of the reproducer at 1 kHz (BENCH_ARGS='--load 2 ...'; '--moving --live-view 3': with and without the live view)"
	@echo "make build            colcon build of ros_ws (install/ under ros_ws/)"

venv: $(STAMP)

$(STAMP): requirements.txt $(PKG_FILES)
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 10), "Python >= 3.10 is needed, found " + sys.version' 
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e $(p))
	touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: $(STAMP) lint
	$(PY) -m pytest $(PYTEST_ARGS)

venv-noble: $(NOBLE_STAMP)

$(NOBLE_STAMP): requirements-noble.txt $(PKG_FILES)
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 10), "Python >= 3.10 is needed, found " + sys.version'
	test -x $(NOBLE_PY) || $(PYTHON) -m venv $(NOBLE_VENV)
	$(NOBLE_PY) -m pip install --quiet --upgrade pip
	$(NOBLE_PY) -m pip install --quiet -r requirements-noble.txt
	$(NOBLE_PY) -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e $(p))
	touch $(NOBLE_STAMP)

# Not part of .ci/run (it takes as long as make test): run it when a dependency changes.
test-noble: $(NOBLE_STAMP)
	AMENT_PREFIX_PATH=$(CURDIR)/$(NOBLE_VENV) ROS_LOG_DIR=$(CURDIR)/$(NOBLE_VENV)/ros_log \
	  $(NOBLE_PY) -m pytest $(PYTEST_ARGS)

test-faults: $(STAMP)
	$(PY) -m pytest -m faults $(PYTEST_ARGS)

demo: $(STAMP)
	$(PY) -m tp_gmm_examples.demo_pipeline all $(DEMO_ARGS)

example-place: $(STAMP)
	$(PY) -m tp_gmm_examples.example_place $(EXAMPLE_ARGS)

train: $(STAMP)
	$(PY) -m tp_gmm_examples.demo_pipeline train --bag-dir $(BAGS) --model $(MODEL)

reproduce: $(STAMP)
	test -f $(MODEL) || $(MAKE) train
	$(PY) -m tp_gmm_examples.demo_pipeline reproduce --model $(MODEL) $(DEMO_ARGS)

bench-core: $(STAMP)
	$(PY) benchmarks/bench_core.py

bench-paper: $(STAMP)
	$(PY) benchmarks/bench_paper.py $(BENCH_ARGS)

bench-place: $(STAMP)
	$(PY) benchmarks/bench_place.py

bench-steering: $(STAMP)
	$(PY) benchmarks/bench_steering.py $(BENCH_ARGS)

bench-selection: $(STAMP)
	PYTHONPATH=tests/support $(PY) -m bench_selection $(BENCH_ARGS)

bench-sim: $(STAMP)
	$(PY) benchmarks/bench_sim.py

bench-impedance: $(STAMP)
	$(PY) benchmarks/bench_impedance.py --output results/impedance_benchmark.json

bench-detector: $(STAMP)
	PYTHONPATH=tests/support $(PY) -m bench_detector

bench-reproducer: $(STAMP)
	$(PY) benchmarks/bench_reproducer.py --rate 1000 --seconds 30 $(BENCH_ARGS)

build: $(STAMP)
	cd ros_ws && source ../$(VENV)/bin/activate && colcon build

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log .pytest_cache
