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
TEST_WORKERS ?= 2   # pytest-xdist workers: one per core of the 2-core machines the suite is sized for

.PHONY: all install demo test test-all bench sweep scenarios openfoam browser map-picture docs cavity-flow clean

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

## browser: Debian's Chromium, the real browser the test of `report --html` opens the page in (Playwright)
CHROMIUM ?= /usr/bin/chromium
browser:
	@if [ ! -x $(CHROMIUM) ]; then \
		echo "installing Debian package chromium (needs root and apt-get)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	fi
	@test -x $(CHROMIUM) || { echo "chromium is not installed and could not be installed"; exit 1; }

## test: install, install OpenFOAM and Chromium, run the whole test suite (under 20 minutes on 2 cores)
test: $(STAMP) openfoam browser
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q -n $(TEST_WORKERS) $(PYTEST_ARGS)

## bench: speed benchmarks, side by side with the baselines; JSON in bench/results/
bench: $(STAMP) openfoam
	$(PY) bench/run.py
	$(PY) bench/leeway.py

## sweep: the lambda sweep of the cavity on Dask (12 lambdas x dynamic/static, T = 900 s) with the paper's Eulerian
## transport (weno5), then the same with m as particles beside it; CSVs + figures into docs/figures/
SWEEP_ROOT ?= cases/sweep
SWEEP_ARGS ?=
sweep: $(STAMP)
	$(ES) sweep --root $(SWEEP_ROOT) $(SWEEP_ARGS)
	cp $(SWEEP_ROOT)/sweep.csv docs/figures/sweep.csv && cp $(SWEEP_ROOT)/sweep.png docs/figures/sweep.png
	$(ES) sweep --root $(SWEEP_ROOT)-particles --set transport.scheme=particles $(SWEEP_ARGS)
	cp $(SWEEP_ROOT)-particles/sweep.csv docs/figures/sweep-particles.csv
	cp $(SWEEP_ROOT)-particles/sweep.png docs/figures/sweep-particles.png

## scenarios: the scenario suite (6 Unije layouts x 3 seeds x with/without compensation, full size) and the cavity
## scenario with both potentials; CSVs into bench/results/ (about 20 + 2 min on 2 cores)
scenarios: $(STAMP)
	$(PY) bench/scenarios.py
	$(PY) bench/cavity.py

## cavity-flow: the paper's cavity flow by real OpenFOAM (simpleFoam k-omega SST, ~15 min), into templates/cavity/
cavity-flow: $(STAMP) openfoam
	$(PY) templates/cavity/simplefoam_flow.py

## map-picture: the picture of `report --html` in README.md (the Unije template run, its page in Chromium)
map-picture: $(STAMP) browser
	$(PY) docs/map_picture.py

## docs: regenerate the key table of docs/case-format.md from the set-up schema
docs: $(STAMP)
	$(PY) -m ergosearch.docs docs/case-format.md

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache
