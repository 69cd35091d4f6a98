# cloudaae_ros: set-up, tests and the demo. `make demo` runs the main job, `make test` the suite.
SHELL := /bin/bash
PYTHON_BASE ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
APT_STAMP := $(VENV)/.apt
VISION_STAMP := $(VENV)/.vision_msgs
VISION_SRC := interfaces/vision_msgs
VISION_MARK := $(VENV)/share/vision_msgs/built_by_cloudaae_ros
VISION_BUILD := $(VENV)/build/vision_msgs
TF2_STAMP := $(VENV)/.tf2_msgs
TF2_SRC := interfaces/tf2_msgs
TF2_MARK := $(VENV)/share/tf2_msgs/built_by_cloudaae_ros
TF2_BUILD := $(VENV)/build/tf2_msgs

.PHONY: all setup test demo benchmarks clean

all: test

$(APT_STAMP):
	@mkdir -p $(VENV)
	@if ! ldconfig -p | grep -q libusb-1.0.so.0; then \
	  echo "installing libusb-1.0-0 (needed by Open3D)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0; \
	fi
	@if ! command -v cmake >/dev/null || ! command -v g++ >/dev/null || ! command -v make >/dev/null; then \
	  echo "installing cmake, g++ and make (needed to build the vision_msgs interfaces)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq cmake g++ make; \
	fi
	@touch $@

$(STAMP): requirements.txt $(APT_STAMP)
	@test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	@# The source tree goes on the venv's path (no build step; colcon installs it for ROS).
	$(PY) -c "import sysconfig, pathlib; pathlib.Path(sysconfig.get_paths()['purelib'], 'cloudaae_ros_src.pth').write_text('$(CURDIR)\\n')"
	@touch $@

# vision_msgs (Jazzy 4.x interfaces): a ROS install's package is used as it is; where
# `import vision_msgs.msg` fails, interfaces/vision_msgs is built with the rosidl generators from
# PyPI and installed into the venv's prefix (rebuilt when its sources change).
$(VISION_STAMP): $(STAMP) $(VISION_SRC)/CMakeLists.txt $(VISION_SRC)/package.xml \
		$(VISION_SRC)/requirements-build.txt $(wildcard $(VISION_SRC)/msg/*.msg)
	@if [ ! -f $(VISION_MARK) ] && $(PY) -c "import vision_msgs.msg" 2>/dev/null; then \
	  echo "vision_msgs: using the installed package"; \
	else \
	  echo "vision_msgs: building $(VISION_SRC) into $(VENV)" && \
	  $(PY) -m pip install -q -r $(VISION_SRC)/requirements-build.txt && \
	  rm -rf $(VISION_BUILD) && \
	  cmake -S $(VISION_SRC) -B $(VISION_BUILD) -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
	    -DCMAKE_INSTALL_PREFIX=$(abspath $(VENV)) -DCMAKE_PREFIX_PATH=$(abspath $(VENV)) \
	    -DPython3_EXECUTABLE=$(abspath $(PY)) > $(VENV)/vision_msgs_cmake.log && \
	  cmake --build $(VISION_BUILD) -j$$(nproc) > $(VENV)/vision_msgs_build.log && \
	  cmake --install $(VISION_BUILD) > $(VENV)/vision_msgs_install.log && \
	  touch $(VISION_MARK) && \
	  $(PY) -c "import vision_msgs.msg; vision_msgs.msg.Detection3DArray()" || \
	  { echo "vision_msgs build failed: see $(VENV)/vision_msgs_*.log"; exit 1; }; \
	fi
	@touch $@

# tf2_msgs (Jazzy's TFMessage and the rest, for /tf): the same as vision_msgs, from
# interfaces/tf2_msgs where `import tf2_msgs.msg` fails.
$(TF2_STAMP): $(STAMP) $(TF2_SRC)/CMakeLists.txt $(TF2_SRC)/package.xml \
		$(TF2_SRC)/requirements-build.txt $(wildcard $(TF2_SRC)/msg/*.msg) \
		$(wildcard $(TF2_SRC)/srv/*.srv) $(wildcard $(TF2_SRC)/action/*.action)
	@if [ ! -f $(TF2_MARK) ] && $(PY) -c "import tf2_msgs.msg" 2>/dev/null; then \
	  echo "tf2_msgs: using the installed package"; \
	else \
	  echo "tf2_msgs: building $(TF2_SRC) into $(VENV)" && \
	  $(PY) -m pip install -q -r $(TF2_SRC)/requirements-build.txt && \
	  rm -rf $(TF2_BUILD) && \
	  cmake -S $(TF2_SRC) -B $(TF2_BUILD) -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
	    -DCMAKE_INSTALL_PREFIX=$(abspath $(VENV)) -DCMAKE_PREFIX_PATH=$(abspath $(VENV)) \
	    -DPython3_EXECUTABLE=$(abspath $(PY)) > $(VENV)/tf2_msgs_cmake.log && \
	  cmake --build $(TF2_BUILD) -j$$(nproc) > $(VENV)/tf2_msgs_build.log && \
	  cmake --install $(TF2_BUILD) > $(VENV)/tf2_msgs_install.log && \
	  touch $(TF2_MARK) && \
	  $(PY) -c "import tf2_msgs.msg; tf2_msgs.msg.TFMessage()" || \
	  { echo "tf2_msgs build failed: see $(VENV)/tf2_msgs_*.log"; exit 1; }; \
	fi
	@touch $@

setup: $(STAMP) $(VISION_STAMP) $(TF2_STAMP)

test: setup
	$(PY) -m pytest -q test

demo: setup
	$(PY) -m cloudaae_ros demo

benchmarks: setup
	for b in synthesis training inference node_latency overlay; do $(PY) -m benchmarks.$$b || exit 1; done

clean:
	rm -rf $(VENV) build install log .pytest_cache
