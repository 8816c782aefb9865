# contractflight: the two set-up commands (README) and the benchmarks.
# Each target creates .venv when absent and installs the project into it (editable).
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test test-slow test-all lint bench install clean wheel image test-containers test-autopilot

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	# MAVProxy, the stock ground station the tests talk to, without its map/terrain extras:
	# its requirements pull the non-headless opencv-python over opencv-python-headless
	$(BIN)/python -m pip install --quiet --no-deps 'MAVProxy>=1.8.70' 'pyserial>=3.5'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/contractflight demo

# lint: ruff (rules in pyproject.toml [tool.ruff]) and mypy ([tool.mypy]) over the whole tree.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# The suite in two tiers (README, "What make test runs"). SLOW_TIER: the marker expression of
# the slow tier; every test is in exactly one tier. test: lint first (a lint failure stops
# here), then the fast tier. test-slow: the slow tier. test-all: lint, then both in one run.
# pytest exits 5 when a target selects no test: make fails on it, never a silent pass.
SLOW_TIER := slow or containers or autopilot

test: lint
	$(BIN)/python -m pytest -q -m "not ($(SLOW_TIER))"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m "$(SLOW_TIER)"

test-all: lint
	$(BIN)/python -m pytest -q

# Containers (README, "Containers"; docs/containers.md). wheel: the project's wheel and every
# dependency's in build/wheelhouse (from pip's index or cache; the dependencies again only
# when pyproject.toml changes). image: deploy/Containerfile built from that wheelhouse on a
# local Debian base when no registry answers (deploy/image.sh). CONTAINERS_CONF: podman
# settings this kind of host needs (runc; no default ulimits), unless you set your own.
WHEELHOUSE := build/wheelhouse
export CONTAINERS_CONF ?= $(CURDIR)/deploy/containers.conf

$(WHEELHOUSE)/.deps: pyproject.toml | $(BIN)/python
	rm -rf $(WHEELHOUSE) build/lib
	$(BIN)/python -m pip wheel --quiet -w $(WHEELHOUSE) .
	touch $@

# SOURCE_DATE_EPOCH: the wheel's bytes depend on the sources only, so an unchanged tree
# hits the image's layer cache (keyed on the wheelhouse's sha256).
wheel: $(WHEELHOUSE)/.deps
	rm -rf build/lib $(WHEELHOUSE)/contractflight-*.whl
	SOURCE_DATE_EPOCH=315532800 $(BIN)/python -m pip wheel --quiet --no-deps -w $(WHEELHOUSE) .

image: wheel
	WHEELHOUSE=$(WHEELHOUSE) deploy/image.sh

# test-containers: the stack as containers (tests/containers, which build the image with
# `make image` first); `make test-slow` runs the same tests when podman is installed and
# skips them, saying why, when not.
test-containers: $(STAMP)
	$(BIN)/python -m pytest -q tests/containers

# test-autopilot: the tests against real PX4 / ArduPilot SITL firmware (tests/autopilot), built
# outside the repository by deploy/sitl/build-px4.sh and build-ardupilot.sh (deploy/sitl/README.md;
# CF_PX4_SITL / CF_ARDUPILOT_SITL point elsewhere). `make test-slow` runs them too, or skips
# them with the reason when a binary is absent; the known-open ones (xfail, run=False) only here.
test-autopilot: $(STAMP)
	$(BIN)/python -m pytest -q -m autopilot --runxfail tests/autopilot

bench: $(STAMP)
	$(BIN)/python -m tests.bench.run --out BENCHMARKS.md

clean:
	rm -rf $(VENV) build *.egg-info
