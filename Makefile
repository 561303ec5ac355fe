# The two README commands are `make demo` and `make test`; each does the whole set-up from a fresh clone first.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
BUILD := build
JAR := $(BUILD)/ecs_lcm.jar
BRIDGE_BUILD := $(BUILD)/firmware_bridge
LCM_CMAKE_DIR = $(shell $(PY) -c 'import lcm, pathlib; print(pathlib.Path(lcm.__file__).parent.parent / "lib/lcm/cmake")')

.PHONY: setup sysdeps loopback venv bridge jar demo test pytest ctest spy lcmtypes clean

setup: sysdeps venv jar bridge loopback

sysdeps:
	@bash tools/install-system-deps.sh

venv: $(VENV)/.installed
$(VENV)/.installed: setup.cfg pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[sim,dev,train]'
	@touch $@

jar: $(JAR)
$(JAR): $(VENV)/.installed $(wildcard lcmtypes/*.lcm)
	$(PY) tools/lcmtypes.py jar $(JAR)

# The C++ tests run on the twin config's own numbers: the flags ecs-bridge hands the bridge (firmware_bridge/test/).
bridge: $(VENV)/.installed
	cmake -S firmware_bridge -B $(BRIDGE_BUILD) -Dlcm_DIR=$(LCM_CMAKE_DIR) -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
	$(PY) -m ecs_runtime.bridge_process --print-flags > $(BRIDGE_BUILD)/twin.flags
	cmake --build $(BRIDGE_BUILD) -j 2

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

spy: setup
	tools/lcm-spy

clean:
	rm -rf $(BUILD) $(VENV)
