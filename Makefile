# Quick start: `make demo` (set up, then the closed-loop demo) and `make test` (set up, then
# the full test suite). Both run inside a private network namespace (scripts/netns).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.fdtsmc-installed

.PHONY: demo test test-fast test-low-simd test-old-numpy old-numpy coverage mutation lint docs paper study bench setup clean

setup: $(STAMP)

$(STAMP): setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[ros,test]'
	touch $(STAMP)

demo: $(STAMP)
	scripts/netns $(VENV)/bin/fdtsmc demo

# Two runs, so the independent tests share the two cores: the in-process tiers (pure, slow)
# on two xdist workers, a module to a worker (--dist loadfile: a module fixture, such as the
# wheel test_wheel_install builds in the tree, is made once), then the tiers that run real
# processes against the wall clock (ros, hardware) one at a time, beside the stall probe
# (test/conftest.py). Both always run; the first failure's status is the result.
test: $(STAMP)
	@rc=0; \
	scripts/netns $(PY) -m pytest -q -rfER -p no:cacheprovider -n 2 --dist loadfile -m "pure or slow" test || rc=$$?; \
	scripts/netns $(PY) -m pytest -q -rfER -m "ros or hardware" test || { r=$$?; [ $$rc -ne 0 ] || rc=$$r; }; \
	exit $$rc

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

# Mutation testing of the safety core (docs/design/testing.md, "Mutation testing"): mutmut
# changes each module of MUTATION_CORE one small edit at a time (a flipped comparison, a
# constant off by one, a dropped call) and runs MUTATION_TESTS, the pure tests, against each
# mutant; a mutant no test fails survives. The checkout is copied to MUTATION_DIR first and
# mutmut's [mutmut] section written into the copy's setup.cfg from these variables, so the
# checkout is never mutated, mutants/ never lands in it, and the module and test lists have
# one home each (13-19 min here: 1796 mutants, 2 workers at nice 10 beside a study). Prints
# killed / survived / timeout per module and each survivor, and fails when a module or the
# total kills under MUTATION_MIN percent (a timeout counts as killed: the tests stopped the
# mutant; 83: can/bridge.py's figure, the others are at 96-100 %). After it,
# `cd $(MUTATION_DIR) && $(abspath $(VENV))/bin/mutmut show NAME` shows one mutant's diff.
MUTATION_CORE ?= $(SAFETY_CORE)
MUTATION_TESTS ?= $(SAFETY_TESTS) $(sort $(wildcard test/test_safety_mutants*.py))
MUTATION_MIN := 83
MUTATION_DIR ?= /tmp/fdtsmc_ros-mutation
MUTATION_JOBS ?= 2
# A mutant that makes a test wait out one of its real-time bounds (a find_drive timeout, a
# stop's join) fails that test here (pytest-timeout) instead of waiting out mutmut's own limit
# (15 x the tests' time, 90 s on the hot paths); the slowest test takes 0.4 s unmutated.
MUTATION_TEST_TIMEOUT ?= 10
MUTMUT := $(abspath $(VENV))/bin/mutmut

mutation: $(STAMP)
	rm -rf $(MUTATION_DIR) && mkdir -p $(MUTATION_DIR)
	tar -c --exclude=./.git --exclude=./.venv --exclude=./out --exclude=./mutants \
	  --exclude='./.*_cache' --exclude=./.hypothesis --exclude=__pycache__ . \
	  | tar -x -C $(MUTATION_DIR)
	printf '%s\n' '' '[mutmut]' 'source_paths = fdtsmc_ros' \
	  'also_copy =' '  config' '  bags' '  resource' '  package.xml' \
	  'only_mutate =' $(foreach m,$(MUTATION_CORE),'  $(subst .,/,$(m)).py') \
	  'pytest_add_cli_args_test_selection =' $(foreach t,$(MUTATION_TESTS),'  $(t)') \
	  'pytest_add_cli_args =' '  -p' '  no:cacheprovider' '  -m' '  pure or slow' \
	  '  --timeout=$(MUTATION_TEST_TIMEOUT)' \
	  >> $(MUTATION_DIR)/setup.cfg
	cd $(MUTATION_DIR) && scripts/netns $(MUTMUT) run --max-children $(MUTATION_JOBS) > mutmut-run.log 2>&1 \
	  || { tail -40 mutmut-run.log; exit 1; }
	cd $(MUTATION_DIR) && $(MUTMUT) results --all true | awk -F': ' -v min=$(MUTATION_MIN) ' \
	  { n = split($$1, a, "."); m = a[1]; for (i = 2; i < n; i++) m = m "." a[i]; \
	    sub(/^ +/, "", m); if (!(m in t)) order[++k] = m; t[m]++; c[m, $$2]++; \
	    if ($$2 != "killed" && $$2 != "timeout") bad[++nb] = $$1 ": " $$2 } \
	  function row(name, tot, kil, sur, tim) { r = tot ? 100 * (kil + tim) / tot : 0; \
	    printf "%-32s %7d %7d %8d %7d %6d %6.1f%%\n", name, tot, kil, sur, tim, \
	      tot - kil - sur - tim, r; if (r < min) low = low " " name } \
	  END { printf "%-32s %7s %7s %8s %7s %6s %7s\n", "module", "mutants", "killed", \
	      "survived", "timeout", "other", "killed"; \
	    for (j = 1; j <= k; j++) { m = order[j]; T += t[m]; K += c[m, "killed"]; \
	      S += c[m, "survived"]; O += c[m, "timeout"]; \
	      row(m, t[m], c[m, "killed"], c[m, "survived"], c[m, "timeout"]) } \
	    row("total", T, K, S, O); for (j = 1; j <= nb; j++) print bad[j]; \
	    if (!T) { print "no mutants"; exit 1 } \
	    if (low != "") { print "under MUTATION_MIN = " min " %:" low; exit 1 } }'

paper: $(STAMP)
	$(VENV)/bin/fdtsmc paper --out out/paper

study: $(STAMP)
	$(VENV)/bin/fdtsmc study --out out/study

bench: $(STAMP)
	scripts/netns $(VENV)/bin/fdtsmc bench --json out/bench.json

clean:
	rm -rf $(VENV) out build install log
