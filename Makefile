# The two README commands are `make demo` and `make test`; each does the whole set-up from a fresh clone first.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
BUILD := build
JAR := $(BUILD)/ecs_lcm.jar
BRIDGE_BUILD := $(BUILD)/firmware_bridge
FRANKA_BUILD := $(BUILD)/firmware_bridge_franka
LCM_CMAKE_DIR = $(shell $(PY) -c 'import lcm, pathlib; print(pathlib.Path(lcm.__file__).parent.parent / "lib/lcm/cmake")')

.PHONY: setup sysdeps loopback venv bridge franka jar demo test pytest ctest spy lcmtypes bundle clean

setup: sysdeps venv jar bridge franka loopback

sysdeps:
	@bash tools/install-system-deps.sh

venv: $(VENV)/.installed
$(VENV)/.installed: setup.cfg pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[sim,dev,train,bench,view,scale]'
	@touch $@

jar: $(JAR)
$(JAR): $(VENV)/.installed $(wildcard lcmtypes/*.lcm)
	$(PY) tools/lcmtypes.py jar $(JAR)

# The C++ tests run on the twin config's own numbers: the flags ecs-bridge hands the bridge (firmware_bridge/test/).
bridge: $(VENV)/.installed
	cmake -S firmware_bridge -B $(BRIDGE_BUILD) -Dlcm_DIR=$(LCM_CMAKE_DIR) -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
	$(PY) -m ecs_runtime.bridge_process --print-flags > $(BRIDGE_BUILD)/twin.flags
	cmake --build $(BRIDGE_BUILD) -j 2

# The bridge a second time, with the franka backend against libfranka 0.9.2 (the system's, or the vendored one built
# into build/libfranka), and that backend's tests against a fake FCI peer. The twin's bridge is the one above.
franka: $(VENV)/.installed
	@franka_dir=$$(bash tools/build-libfranka.sh $(BUILD)) && \
	cmake -S firmware_bridge -B $(FRANKA_BUILD) -Dlcm_DIR=$(LCM_CMAKE_DIR) -DECS_WITH_LIBFRANKA=ON \
	      -DFranka_DIR=$$franka_dir -DECS_TWIN_TESTS=OFF -DECS_LIBFRANKA_SOURCE_DIR=$(CURDIR)/$(BUILD)/libfranka-src \
	      -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
	cmake --build $(FRANKA_BUILD) -j 2

loopback:
	@bash tools/setup-lcm-loopback.sh

# Regenerate the committed Python types after editing lcmtypes/*.lcm.
lcmtypes: $(VENV)/.installed
	$(PY) tools/lcmtypes.py python

demo: setup
	$(VENV)/bin/ecs-doctor
	$(VENV)/bin/ecs-runtime --goal goals/straight.json

test: setup
	$(MAKE) --no-print-directory pytest ctest

pytest:
	$(PY) -m pytest -q -n auto

ctest:
	ctest --test-dir $(BRIDGE_BUILD) --output-on-failure
	ctest --test-dir $(FRANKA_BUILD) --output-on-failure

spy: setup
	tools/lcm-spy

# The offline bundle for a robot PC (dist/ecs-bundle: the twin lock's wheels, the ecs wheel, the franka bridge,
# install.sh); tools/bundle.py says what is in it.
bundle: setup
	$(PY) tools/bundle.py

clean:
	rm -rf $(BUILD) $(VENV)
