# cloudaae_ros: set-up, tests and the demo. `make demo` runs the main job, `make test` the suite.
SHELL := /bin/bash
PYTHON_BASE ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
APT_STAMP := $(VENV)/.apt

.PHONY: all setup test demo benchmarks clean

all: test

$(APT_STAMP):
	@mkdir -p $(VENV)
	@if ! ldconfig -p | grep -q libusb-1.0.so.0; then \
	  echo "installing libusb-1.0-0 (needed by Open3D)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0; \
	fi
	@touch $@

$(STAMP): requirements.txt $(APT_STAMP)
	@test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	@# The source tree goes on the venv's path (no build step; colcon installs it for ROS).
	$(PY) -c "import sysconfig, pathlib; pathlib.Path(sysconfig.get_paths()['purelib'], 'cloudaae_ros_src.pth').write_text('$(CURDIR)\\n')"
	@touch $@

setup: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q test

demo: $(STAMP)
	$(PY) -m cloudaae_ros demo

benchmarks: $(STAMP)
	for b in synthesis training inference node_latency overlay; do $(PY) -m benchmarks.$$b || exit 1; done

clean:
	rm -rf $(VENV) build install log .pytest_cache
