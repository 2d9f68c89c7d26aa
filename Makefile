# spacearm: `make demo` (the main job) and `make test`. Both create .venv if missing.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
PIP     := $(VPY) -m pip
CONSTR  := requirements/constraints.txt
STAMP   := $(VENV)/.installed
TSTAMP  := $(VENV)/.installed-test
PINFAST := $(VENV)/.pinfast

.PHONY: demo test test-native-off install lint bench bench-quick docs clean

$(VPY):
	$(PY) -m venv $(VENV)
	$(PIP) install -q --upgrade "pip>=23"

$(STAMP): $(VPY) pyproject.toml setup.py $(CONSTR) src/spacearm/native/kernels.c src/spacearm/native/svd.c \
          src/spacearm/native/svf.h src/spacearm/native/kernels.h
	$(PIP) install -q -c $(CONSTR) -e .
	touch $@

# optional C++ fast path over Pinocchio's C++ API (falls back to Python if it cannot build)
$(PINFAST): $(STAMP) build_pinfast.py src/spacearm/native/pinfast.cpp src/spacearm/native/kernels.c \
            src/spacearm/native/svd.c src/spacearm/native/svf.h src/spacearm/native/kernels.h
	$(PIP) install -q -c $(CONSTR) -e '.[fast]'
	$(VPY) build_pinfast.py --quiet --optional --check
	touch $@

$(TSTAMP): $(STAMP)
	$(PIP) install -q -c $(CONSTR) -e '.[test]'
	touch $@

install: $(STAMP) $(PINFAST)

demo: $(STAMP) $(PINFAST)
	$(VENV)/bin/spacearm reproduce --out results
	$(VENV)/bin/spacearm simulate scenarios/panda-on-satellite.toml --dynamic \
	  --out results/panda-on-satellite/dynamic.csv
	$(VENV)/bin/spacearm simulate scenarios/panda-on-satellite-reactionless.toml --dynamic \
	  --out results/panda-on-satellite-reactionless/dynamic.csv

test: $(TSTAMP) $(PINFAST)
	$(VPY) -m pytest

# the reference (numpy / Python) paths: run with SPACEARM_NATIVE=off (.ci/run does)
test-native-off: $(TSTAMP)
	$(VPY) -m pytest tests/parity tests/integration/test_rt.py tests/integration/test_dynamic_sim.py \
	    tests/unit/test_kinematic_modes.py

lint: $(TSTAMP)
	$(VENV)/bin/ruff check src tests benchmarks

# every benchmark (benchmarks/*.py), each timing ours against a baseline in the same run and
# printing its ratio line (README.md, "Checks"); bench-quick runs each in its --quick mode
# (CI: none can rot). About half an hour in full on this machine.
bench: $(TSTAMP) $(PINFAST)
	@set -e; for f in benchmarks/*.py; do echo "== $$f"; $(VPY) $$f; done

bench-quick: $(TSTAMP) $(PINFAST)
	@set -e; for f in benchmarks/*.py; do echo "== $$f --quick"; $(VPY) $$f --quick; done

# the numbers, tables, maps and screenshot the docs quote, measured again (about half an hour;
# spacearm.experiments.docs_numbers; needs Debian's chromium for the screenshot)
docs: $(TSTAMP) $(PINFAST)
	$(VPY) -m spacearm.experiments.docs_numbers --measure all

clean:
	rm -rf $(VENV) build src/*.egg-info src/spacearm/native/*.so
