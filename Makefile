# Quick start: `make demo` (set up, then the closed-loop demo) and `make test` (set up, then
# the full test suite). Both run inside a private network namespace (scripts/netns).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.fdtsmc-installed

.PHONY: demo test test-fast test-low-simd test-old-numpy old-numpy coverage lint docs paper study bench setup clean

setup: $(STAMP)

$(STAMP): setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[ros,test]'
	touch $(STAMP)

demo: $(STAMP)
	scripts/netns $(VENV)/bin/fdtsmc demo

test: $(STAMP)
	scripts/netns $(PY) -m pytest -q -rfER test

# Style, formatting, import contracts (.importlinter) and strict types on the core (mypy.ini).
lint: $(STAMP)
	$(VENV)/bin/ruff check fdtsmc_ros test setup.py
	$(VENV)/bin/ruff format --check fdtsmc_ros test setup.py
	$(VENV)/bin/lint-imports
	$(VENV)/bin/mypy

# The site (mkdocs.yml, --strict: no warnings) after checking that the generated reference
# is current and no results page is older than the code that makes it (fdtsmc docs --check).
# `fdtsmc docs` rewrites the reference after a change to a parameter table, a parser or a topic.
docs: $(STAMP)
	$(VENV)/bin/fdtsmc docs --check
	$(VENV)/bin/mkdocs build --strict --quiet

# The pure tests (no ROS 2 process, nothing slow).
test-fast: $(STAMP)
	scripts/netns $(PY) -m pytest -q -m "not ros and not slow" test

# The pure tier where floating point takes another path (docs/design/testing.md): numpy's
# SIMD dispatch lowered to its baseline, and the oldest numpy the tests' SciPy admits
# (the package's own floor is numpy>=1.24), installed apart and put first on PYTHONPATH,
# with the committed bag's replay bound and the batched agreement. Two workers (xdist).
LOW_SIMD := X86_V3 X86_V4 AVX512_ICL
OLD_NUMPY := 1.26.4
OLD_NUMPY_DIR := $(VENV)/old-numpy
PURE := -q -p no:cacheprovider -n 2 -m pure test
OLD_NUMPY_EXTRA := test/test_bag_samples.py test/test_study.py -k "batched or replays"

test-low-simd: $(STAMP)
	NPY_DISABLE_CPU_FEATURES="$(LOW_SIMD)" scripts/netns $(PY) -m pytest $(PURE)

$(OLD_NUMPY_DIR)/.installed: $(STAMP)
	$(PY) -m pip install -q --target $(OLD_NUMPY_DIR) --no-deps numpy==$(OLD_NUMPY)
	touch $@

old-numpy: $(OLD_NUMPY_DIR)/.installed

test-old-numpy: $(OLD_NUMPY_DIR)/.installed
	PYTHONPATH=$(OLD_NUMPY_DIR) scripts/netns $(PY) -c \
	  'import numpy; assert numpy.__version__ == "$(OLD_NUMPY)", numpy.__version__'
	PYTHONPATH=$(OLD_NUMPY_DIR) scripts/netns $(PY) -m pytest $(PURE)
	PYTHONPATH=$(OLD_NUMPY_DIR) scripts/netns $(PY) -m pytest -q -p no:cacheprovider \
	  $(OLD_NUMPY_EXTRA)

# Branch coverage of the safety core (docs/design/testing.md, "Safety core coverage"): the
# bridge (BridgeCore's state machine and watchdogs, BridgeRunner's bus thread), arming, the
# command gate, the axis monitor and the controller's supervisor, from the pure tests that
# exercise them without ROS, listed here (about 15 s); the table names every missed branch
# and the target fails below SAFETY_COVERAGE_MIN percent (statements and branches, total).
SAFETY_CORE := fdtsmc_ros.can.bridge fdtsmc_ros.can.arming fdtsmc_ros.can.command_gate \
  fdtsmc_ros.can.axis_monitor fdtsmc_ros.control.supervisor
SAFETY_TESTS := test/test_bridge_stop_paths.py test/test_can_arming.py \
  test/test_can_bridge_core.py test/test_supervisor_core.py \
  test/test_safety_branches_core.py test/test_safety_branches_runner.py
SAFETY_COVERAGE_MIN := 100

coverage: $(STAMP)
	COVERAGE_FILE=$(VENV)/.coverage-safety scripts/netns $(PY) -m pytest -q -p no:cacheprovider \
	  -m "pure or slow" $(foreach m,$(SAFETY_CORE),--cov=$(m)) --cov-branch \
	  --cov-report=term-missing --cov-fail-under=$(SAFETY_COVERAGE_MIN) $(SAFETY_TESTS)

paper: $(STAMP)
	$(VENV)/bin/fdtsmc paper --out out/paper

study: $(STAMP)
	$(VENV)/bin/fdtsmc study --out out/study

bench: $(STAMP)
	scripts/netns $(VENV)/bin/fdtsmc bench --json out/bench.json

clean:
	rm -rf $(VENV) out build install log
