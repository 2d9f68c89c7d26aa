# spacearm: `make demo` (the main job) and `make test`. Both create .venv if missing.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
PIP     := $(VPY) -m pip
CONSTR  := requirements/constraints.txt
STAMP   := $(VENV)/.installed
TSTAMP  := $(VENV)/.installed-test

.PHONY: demo test install lint bench clean

$(VPY):
	$(PY) -m venv $(VENV)
	$(PIP) install -q --upgrade "pip>=23"

$(STAMP): $(VPY) pyproject.toml setup.py $(CONSTR) src/spacearm/_kernels.c src/spacearm/_svd.c
	$(PIP) install -q -c $(CONSTR) -e .
	touch $@

$(TSTAMP): $(STAMP)
	$(PIP) install -q -c $(CONSTR) -e '.[test]'
	touch $@

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/spacearm reproduce --out results

test: $(TSTAMP)
	$(VPY) -m pytest

lint: $(TSTAMP)
	$(VENV)/bin/ruff check src tests benchmarks

bench: $(STAMP)
	$(VPY) benchmarks/model_quantities.py

clean:
	rm -rf $(VENV) build src/*.egg-info
