# PAM/POGO workcell. Newcomers need two targets: `make demo` and `make test`.
# Both install what is missing (idempotently, into .venv/ and install/) before doing their work.
SHELL := /bin/bash
VENV := .venv
DEPS_STAMP := $(VENV)/.deps-installed
BUILD_STAMP := install/.built
PKG_DIRS := pam_pogo_msgs src/pam_pogo_core pam_pogo_common pam_pogo_sim pam_pogo_control pam_pogo_safety
# Rebuild when package manifests, entry points or interfaces change (Python code is symlinked).
BUILD_INPUTS := $(shell find $(PKG_DIRS) -name package.xml -o -name setup.py -o -name setup.cfg \
                  -o -name CMakeLists.txt -o -name '*.msg' -o -name '*.srv' 2>/dev/null) \
                $(shell find config -type f 2>/dev/null)
BENCH ?=
PYTEST_ARGS ?=

.PHONY: demo test test-quick bench deps build lock clean

demo: $(BUILD_STAMP)
	./pam-pogo demo

test: $(BUILD_STAMP)
	tools/run-tests $(PYTEST_ARGS)

# The edit-test loop: the unit tests that start no node process (no DDS) and run no whole
# session, under 90 s.
test-quick: $(BUILD_STAMP)
	tools/run-tests -m "not graph and not slow" $(PYTEST_ARGS)

bench: $(BUILD_STAMP)
	tools/run-bench $(BENCH)

deps: $(DEPS_STAMP)
build: $(BUILD_STAMP)

$(DEPS_STAMP): requirements.lock tools/bootstrap.sh
	tools/bootstrap.sh deps

$(BUILD_STAMP): $(DEPS_STAMP) $(BUILD_INPUTS)
	tools/bootstrap.sh build

# Re-resolve requirements.in into requirements.lock.
lock: $(DEPS_STAMP)
	$(VENV)/bin/python tools/lock.py

clean:
	rm -rf build install log
