# spo — top-level build. Quick start: `make demo`, `make test`.
# Every target that needs tools depends on `deps`, which installs what is
# missing (Debian packages, project venv) and is a no-op when all is there.
# Quiet by default; `make V=1 ...` prints every command line.

SHELL      := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
ROOT       := $(abspath .)
BUILD      := $(ROOT)/build
VENV       := $(ROOT)/.venv
PY         := $(VENV)/bin/python
PLANT      ?= host_design/examples/paper.toml
OUT        ?= build/design/paper
JOBS       ?= 2
include $(ROOT)/mk/quiet.mk

export ROOT BUILD VENV PY V

# One BLAS thread per process: make -j and pytest-xdist already run a process
# per core, and OpenBLAS threads on top of them oversubscribe the cores (an
# 11 x 11 matrix exponential then takes milliseconds instead of 50 us); the
# results are the same bit for bit.
export OPENBLAS_NUM_THREADS := 1

# Python keeps the bytecode of what it imports under build/pycache, for the
# venv's packages and ours alike: nothing is written into the source tree or
# the venv, and an environment that sets PYTHONDONTWRITEBYTECODE (as this
# machine's does) no longer makes every process compile cvxpy, scipy, pandas
# and dask from source again (7 s of imports instead of 2.6 s, in each of the
# hundred-odd Python processes of `make test`).
unexport PYTHONDONTWRITEBYTECODE
export PYTHONPYCACHEPREFIX := $(BUILD)/pycache

# Debian packages the project needs to build and test; the JDK builds the
# Java LCM types lcm-spy decodes with, libssl-dev is the harness's libcrypto
# (SHA-256), libcli11-dev its command-line parser.
APT_PACKAGES := build-essential libcmocka-dev libeigen3-dev gcc-arm-none-eabi \
                libnewlib-arm-none-eabi libglib2.0-0 python3 python3-venv iproute2 \
                nlohmann-json3-dev libtomlplusplus-dev libssl-dev libcli11-dev \
                default-jdk-headless qemu-system-arm

# pytest: the slowest tests named at the end of every run, and the workers
# of pytest-xdist (one per job); the tests that share a costly session fixture
# carry an xdist_group (the suites' conftest.py), so that one worker computes it.
PYTEST       := $(PY) -m pytest -q -p no:cacheprovider --durations=10 --durations-min=1.0
PYTEST_JOBS  := -n $(JOBS) --dist loadgroup

.PHONY: all deps deps-apt deps-venv test test-parts check demo design designs firmware cross \
        bench soak fuzz lint live spy campaign clean help \
        test-firmware test-cross test-pil pil test-host-design test-harness harness-all harness-common harness-lcmtypes firmware-lib fuzz-replay \
        test-designs check-parts check-firmware check-host-design check-harness

all: firmware

help:
	@echo "make demo    design the paper example, run the harness, write figures and a report"
	@echo "make test    everything CI runs: unit, sanitizer, cross, design and integration tests"
	@echo "make check   the quick tier for the edit-compile loop (lint, plain firmware tests, fast Python tests)"
	@echo "make design PLANT=<file.toml> OUT=<dir>   run the design tool (also: .venv/bin/spo-design)"
	@echo "make designs the example designs the harness uses (rebuilt when their inputs change)"
	@echo "make cross   Cortex-M4F (float) and Cortex-M0+ (fixed point) builds"
	@echo "make pil     the firmware images booted on emulated Cortex-M4F and Cortex-M3 (QEMU), checked against the host build"
	@echo "make bench   benchmarks (design time, observer instructions and footprint, harness speed)"
	@echo "make soak    24 h simulated on both designs across 21 timer wraps -> build/soak/soak.json"
	@echo "make live    live harness run over UDP multicast; make spy: lcm-spy on it"
	@echo "make campaign CAMPAIGN=<file.toml>   Dask campaign of harness runs (default: every example)"
	@echo "make fuzz    libFuzzer runs over the firmware API and the harness's datagram decoding (FUZZ_SECONDS=n; installs clang)"
	@echo "make lint    ruff on all Python; make clean: remove build/"
	@echo "V=1          print every command line; JOBS=n parallel jobs (default 2)"

deps: deps-apt deps-venv

# Installs whichever of APT_PACKAGES is missing; other targets reuse it with
# their own list (`$(MAKE) deps-apt APT_PACKAGES=...`).
deps-apt:
	@missing=""; for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' "$$p" 2>/dev/null | grep -q "ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "deps: installing Debian packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  log=$$(mktemp); \
	  { $$SUDO apt-get update -q && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q \
	      --no-install-recommends $$missing; } > "$$log" 2>&1 || { cat "$$log"; rm -f "$$log"; exit 1; }; \
	  rm -f "$$log"; echo "deps: Debian packages installed"; \
	fi

# The venv is rebuilt only when requirements.txt or pyproject.toml changes:
# the pinned requirements first, then the project itself in editable mode.
# --no-compile: half the install's time goes into byte-compiling every module
# of every package; Python compiles (and caches) only the modules it imports.
# The build backend (setuptools, wheel) is among the pinned requirements, so
# the project install downloads nothing.
deps-venv: $(VENV)/.stamp

$(VENV)/.stamp: requirements.txt pyproject.toml | deps-apt
	@echo "deps: installing the pinned Python packages into $(VENV) (about a minute)"
	@test -x $(PY) || python3 -m venv $(VENV)
	@$(PY) -m pip install -q --disable-pip-version-check --no-compile -r requirements.txt
	@$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation \
	  --no-index -e .
	@touch $@
	@echo "deps: venv ready"

firmware: firmware-lib

cross: deps
	@$(MAKE) -C firmware cross

design: deps
	@$(PY) -m host_design design $(PLANT) --out $(OUT)

# The designs the harness and the integration tests use. Each is rebuilt only
# when its plant file, the design tool (its sources, the firmware header it
# reads the limits from, the venv) changed; the tool replaces the output
# directory as a whole, atomically, so a reader never sees half a design.
DESIGN_NAMES := paper multinode
DESIGN_JSONS := $(foreach d,$(DESIGN_NAMES),$(BUILD)/design/$(d)/design.json)
TOOL_SRCS    := $(shell find $(ROOT)/host_design -name '*.py') $(ROOT)/firmware/include/spo/spo.h

designs: $(DESIGN_JSONS)

$(BUILD)/design/%/design.json: $(ROOT)/host_design/examples/%.toml $(TOOL_SRCS) $(VENV)/.stamp
	@$(PY) -m host_design design $< --out $(@D)

# `make live`, `make spy` and `make demo` may run side by side: their build
# steps hold one lock, so the second waits for the first and then finds
# everything built instead of writing the same files at the same time.
LOCKED := mkdir -p $(BUILD) && flock $(BUILD)/.build.lock

lint: deps-venv
	@$(VENV)/bin/ruff check -q host_design harness tests
	@$(VENV)/bin/ruff format -q --check host_design harness tests
	@echo "lint: ruff check and format passed"

# --- make test: every part, as a graph that `make -j` runs side by side ---
# The firmware tests need no venv, so they build while it installs. They run
# as one serial lane of their own (a make outside the graph's job server,
# -j1), one slot more than the cores: in the graph's job server their many
# short jobs took every slot that came free, so the harness objects, the
# longest chain, waited for them (measured: the harness suite started 60 s
# later); the other JOBS slots run the chain and the Python suites.
test: deps-apt
	@$(MAKE) -k -j$$(($(JOBS) + 1)) test-parts
	@echo "make test: all passed"

# The harness tests are the longest chain (venv, harness objects, designs,
# the suite), so their prerequisites come first, for make to start them first.
test-parts: test-harness test-firmware test-cross test-pil lint test-host-design fuzz-replay

test-firmware: deps-apt
	@MAKEFLAGS= $(MAKE) --no-print-directory -k -j1 -C tests/firmware test V=$(V)

test-cross: deps
	@$(MAKE) -C firmware cross

# The firmware images on emulated Cortex-M machines (firmware/targets/, QEMU),
# their call sequence replayed on the host build: after test-cross, whose
# library objects they link.
test-pil: test-cross designs
	@$(MAKE) -C firmware pil-check

pil: deps designs
	@$(MAKE) -C firmware pil-check

test-host-design: deps-venv
	@$(PYTEST) $(PYTEST_JOBS) tests/host_design

# The LCM types first: the two harness builds below both need them and must
# not generate them at the same time.
harness-lcmtypes: deps-venv
	@$(MAKE) -C harness lcmtypes

# The harness objects no design changes build while the designs are computed;
# the firmware archives are built once here, before the two harness builds
# below would both ask for them.
harness-common: harness-lcmtypes
	@$(MAKE) -C harness common

firmware-lib: deps-apt
	@$(MAKE) -C firmware lib

harness-all: designs harness-common firmware-lib
	@$(MAKE) -C harness all

# After harness-all: the replay build links the harness's own objects.
fuzz-replay: harness-all
	@$(MAKE) -C harness fuzz-replay

# The designs only the harness tests use (tests/harness/built_designs.py),
# designed and built once per content into the campaign cache.
test-designs: harness-common firmware-lib
	@$(PY) tests/harness/built_designs.py

test-harness: harness-all test-designs
	@$(PYTEST) $(PYTEST_JOBS) tests/harness

# The quick tier for the edit-compile loop (well under a minute once built):
# ruff, the firmware tests without sanitizers, and the Python tests not marked
# slow. CI runs `make test`, which runs everything.
CHECK_FW := $(foreach v,f32-c99 q-c99,$(foreach t,test_spo test_paper_run test_arith test_flow test_abi,run/$(v)/$(t)))
check: deps
	@$(MAKE) -j$(JOBS) check-parts
	@echo "make check: all passed (make test runs everything)"

check-parts: lint check-firmware check-host-design check-harness

check-firmware:
	@$(MAKE) -C tests/firmware $(CHECK_FW)

# One pytest per suite: the suites have test modules of the same name.
check-host-design: deps-venv
	@$(PYTEST) -m "not slow" tests/host_design

check-harness: harness-all
	@$(PYTEST) $(PYTEST_JOBS) -m "not slow" tests/harness

demo: deps
	@$(LOCKED) $(MAKE) designs
	@$(LOCKED) $(MAKE) -j$(JOBS) -C harness all
	@$(MAKE) -C harness demo
	@echo
	@echo "demo: design reports  build/design/paper/report.md, build/design/multinode/report.md (each opens with its issued certificate)"
	@echo "demo: conservatism    build/design/paper/conservatism.png, build/design/multinode/conservatism.png"
	@echo "demo: harness results build/demo/ (paper_inputs.png, paper_noise.png, multinode_diss.png, summary.md, summary.json)"

bench: deps designs
	@$(MAKE) -C firmware bench
	@$(PY) -m host_design.bench
	@$(MAKE) -C harness bench
	@$(PY) -m spo_harness.campaign.bench

# Campaigns of harness runs on Dask (docs/harness.md, "Campaigns"); results in
# build/campaigns/<name>/.
CAMPAIGN ?= $(sort $(wildcard harness/campaigns/*.toml))

campaign: designs
	@$(MAKE) -j$(JOBS) -C harness all
	@for c in $(CAMPAIGN); do echo "campaign: $$c"; $(PY) -m spo_harness.campaign "$$c"; done

# 24 h of simulated time per design and build (several minutes); not part of `make test`.
soak: designs
	@$(MAKE) -j$(JOBS) -C harness all
	@$(MAKE) -C harness soak

# Fuzzing needs clang's libFuzzer runtime; it is not part of `make test`.
FUZZ_PACKAGES := clang libclang-rt-14-dev

fuzz: deps designs
	@$(MAKE) deps-apt APT_PACKAGES="$(FUZZ_PACKAGES)"
	@$(MAKE) -C firmware fuzz
	@$(MAKE) -C harness fuzz

live: deps
	@$(LOCKED) $(MAKE) designs
	@$(LOCKED) $(MAKE) -j$(JOBS) -C harness all
	@$(MAKE) -C harness live

spy: deps
	@$(LOCKED) $(MAKE) -C harness jar
	@$(MAKE) -C harness spy

clean:
	$(Q)rm -rf $(BUILD)
