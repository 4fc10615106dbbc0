# ergosearch — set-up, demo, tests and benchmarks. Everything a target needs it installs itself:
# a virtual environment in .venv (Python >= 3.11), and Debian's openfoam for the tests.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
ES     := $(VENV)/bin/ergosearch
STAMP  := $(VENV)/.installed
OPENFOAM_BASHRC := /usr/share/openfoam/etc/bashrc
DEMO   ?= cases/demo
PYTEST_ARGS ?=

.PHONY: all install demo test test-all bench sweep openfoam docs clean

all: demo

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11) and "Python >= 3.11 is needed")'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

## demo: install, then init + run + report of a small cavity case (the main job, end to end)
demo: $(STAMP)
	$(ES) init cavity $(DEMO) --force --set mesh.fvm_cell_size=0.01 --set mesh.fem_size=0.02 \
		--set control.duration=60 --set targets.count=200
	$(ES) run $(DEMO) --restart
	$(ES) report $(DEMO)

## openfoam: Debian's OpenFOAM (v1912), the reference the tests check against
openfoam:
	@if [ ! -f $(OPENFOAM_BASHRC) ]; then \
		echo "installing Debian package openfoam (needs root and apt-get)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq openfoam >/dev/null; \
	fi
	@test -f $(OPENFOAM_BASHRC) || { echo "openfoam is not installed and could not be installed"; exit 1; }

## test: install, install OpenFOAM, run the whole test suite (under 20 minutes on 2 cores)
test: $(STAMP) openfoam
	$(PY) -m pytest -q $(PYTEST_ARGS)

## bench: speed benchmarks, side by side with the baselines; JSON in bench/results/
bench: $(STAMP) openfoam
	$(PY) bench/run.py

## sweep: the lambda sweep of the cavity on Dask (12 lambdas x dynamic/static, T = 900 s), CSV + figure + checks in $(SWEEP_ROOT)
SWEEP_ROOT ?= cases/sweep
SWEEP_ARGS ?= --set transport.scheme=particles  # m as particles: no numerical diffusion round the vortex at small lambda
sweep: $(STAMP)
	$(ES) sweep --root $(SWEEP_ROOT) $(SWEEP_ARGS)

## docs: regenerate the key table of docs/case-format.md from the set-up schema
docs: $(STAMP)
	$(PY) -m ergosearch.docs docs/case-format.md

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache
