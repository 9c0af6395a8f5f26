# Two commands for a fresh machine (see README):
#   make reproduce   set everything up, then reproduce the paper into results/
#   make test        set everything up (Chromium and EGL included), then run the whole test suite
# Everything lives in a project-local virtual environment, .venv/, so a system Python that
# refuses pip installs (PEP 668, "externally managed") is no obstacle.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.birotor-installed
OUT    ?= results
# The MuJoCo plant's compiled step (an XLA FFI handler, birotor.plants.mujoco_build).
FFI    := src/birotor/plants/_mujoco_ffi.so

.PHONY: setup lock browser render reproduce test test-slow test-all lint bench clean

setup: $(STAMP) $(FFI)

# The package and its test extras at the versions of requirements.lock (the set CI passed with:
# a constraints file, so pip installs exactly those versions of what pyproject.toml requires).
$(STAMP): pyproject.toml requirements.lock
	@$(PYTHON) -m venv $(VENV) || { echo "python3 -m venv failed: installing Debian's python3-venv"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq python3-venv >/dev/null && \
	  rm -rf $(VENV) && $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c requirements.lock -e ".[test]"
	@touch $(STAMP)

# Write requirements.lock from .venv (after a change of dependencies, once the suite passes there).
lock:
	@{ sed -n '/^#/p' requirements.lock; $(BIN)/python -m pip freeze --exclude-editable | grep -v '^#'; } \
	  > requirements.lock.tmp && mv requirements.lock.tmp requirements.lock

# Built against the headers jaxlib and mujoco ship, with Debian's g++ when no C++ compiler is
# there. A failed build does not fail the setup: the package imports, the paper and rigid plants
# fly, and the mujoco plant refuses in one line that says how to build it.
$(FFI): $(STAMP) src/birotor/plants/_mujoco_ffi.cc src/birotor/plants/mujoco_build.py
	@if ! command -v c++ >/dev/null 2>&1 && ! command -v g++ >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  echo "installing Debian's g++ for the MuJoCo plant's compiled step"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq g++ >/dev/null; \
	fi
	@$(BIN)/python -m birotor.plants.mujoco_build --quiet || \
	  echo "birotor: continuing without the mujoco plant (the paper and rigid plants work)" >&2

# Headless Chromium for the browser test of the HTML report (Debian's package), when missing.
browser:
	@if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then \
	  :; \
	elif command -v apt-get >/dev/null 2>&1; then \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  echo "installing Debian's chromium for the browser test"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium >/dev/null; \
	else \
	  echo "no chromium and no apt-get: install Chromium for the browser test" >&2; exit 1; \
	fi

# EGL with Mesa's software rasteriser, for MuJoCo's offscreen renderer (birotor animate); when
# missing, animate falls back to matplotlib and its MuJoCo tests skip.
render:
	@if dpkg -s libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null 2>&1; then \
	  :; \
	elif command -v apt-get >/dev/null 2>&1; then \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  echo "installing Debian's EGL (libegl1 libegl-mesa0 libgl1-mesa-dri) for MuJoCo's renderer"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq \
	    --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null; \
	else \
	  echo "no EGL and no apt-get: birotor animate will draw with matplotlib" >&2; \
	fi

reproduce: setup
	$(BIN)/birotor reproduce --out $(OUT)

# The tests run in parallel, one process per core (pytest-xdist; TEST_WORKERS=1 runs them in
# this process), a test file to a process so that its tests share their compiled flights; the
# processes share one persistent compilation cache (tests/conftest.py).
TEST_WORKERS ?= auto
PYTEST := $(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile

# The whole default suite, the browser test included (it fails, not skips, without Chromium).
test: setup browser render
	BIROTOR_REQUIRE_BROWSER=1 $(PYTEST)

test-slow: setup
	$(PYTEST) -m slow

# Every tier: the default suite and the slow one (50 s flights, whole commands, 10x the fuzzing).
test-all: setup browser render
	BIROTOR_REQUIRE_BROWSER=1 $(PYTEST) -m "slow or not slow"

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/python benchmarks/bench_simulate.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .ruff_cache $(FFI)
