# spo — top-level build. Quick start: `make demo`, `make test`.
# Every target that needs tools depends on `deps`, which installs what is
# missing (Debian packages, project venv) and is a no-op when all is there.

SHELL      := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
ROOT       := $(abspath .)
BUILD      := $(ROOT)/build
VENV       := $(ROOT)/.venv
PY         := $(VENV)/bin/python
PLANT      ?= host_design/examples/paper.toml
OUT        ?= build/design/paper
JOBS       ?= 2

export ROOT BUILD VENV PY

# Debian packages the project needs to build and test (issue #2); the JDK
# builds the Java LCM types lcm-spy decodes with.
APT_PACKAGES := build-essential libcmocka-dev libeigen3-dev gcc-arm-none-eabi \
                libnewlib-arm-none-eabi libglib2.0-0 python3 python3-venv iproute2 \
                nlohmann-json3-dev libtomlplusplus-dev default-jdk-headless

.PHONY: all deps deps-apt deps-venv test demo design designs firmware cross \
        bench soak fuzz lint live spy campaign clean help

all: firmware

help:
	@echo "make demo    design the paper example, run the harness, write figures and a report"
	@echo "make test    everything CI runs: unit, sanitizer, cross, design and integration tests"
	@echo "make design PLANT=<file.toml> OUT=<dir>   run the design tool (also: .venv/bin/spo-design)"
	@echo "make designs the example designs the harness uses (rebuilt when their inputs change)"
	@echo "make cross   Cortex-M4F (float) and Cortex-M0+ (fixed point) builds"
	@echo "make bench   benchmarks (design time, observer instructions and footprint, harness speed)"
	@echo "make soak    24 h simulated on both designs across 21 timer wraps -> build/soak/soak.json"
	@echo "make live    live harness run over UDP multicast; make spy: lcm-spy on it"
	@echo "make campaign CAMPAIGN=<file.toml>   Dask campaign of harness runs (default: every example)"
	@echo "make fuzz    libFuzzer runs over the firmware API and the harness's datagram decoding (FUZZ_SECONDS=n; installs clang)"
	@echo "make lint    ruff on all Python; make clean: remove build/"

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
	  $$SUDO apt-get update -q; \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends $$missing; \
	fi

# The venv is rebuilt only when requirements.txt or pyproject.toml changes: the
# pinned requirements first, then the project itself in editable mode (the
# packages host_design and spo_harness and the console scripts pyproject.toml
# names). The build backend (setuptools, wheel)
# is among the pinned requirements, so the project install downloads nothing.
# A venv made before the project was installable holds an spo.pth that put the
# source tree on sys.path; it is removed so that only the installed packages count.
deps-venv: $(VENV)/.stamp

$(VENV)/.stamp: requirements.txt pyproject.toml | deps-apt
	@echo "deps: installing the project venv in $(VENV)"
	@test -x $(PY) || python3 -m venv $(VENV)
	@$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt
	@$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation \
	  --no-index -e .
	@rm -f "$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/spo.pth"
	@touch $@

firmware: deps
	$(MAKE) -C firmware lib

cross: deps
	$(MAKE) -C firmware cross

design: deps
	$(PY) -m host_design design $(PLANT) --out $(OUT)

# The designs the harness and the integration tests use. Each is rebuilt only
# when its plant file, the design tool (its sources, the firmware header it
# reads the limits from, the venv) changed; the tool replaces the output
# directory as a whole, atomically, so a reader never sees half a design.
DESIGN_NAMES := paper multinode
DESIGN_JSONS := $(foreach d,$(DESIGN_NAMES),$(BUILD)/design/$(d)/design.json)
TOOL_SRCS    := $(wildcard $(ROOT)/host_design/*.py) $(ROOT)/firmware/include/spo/spo.h

designs: $(DESIGN_JSONS)

$(BUILD)/design/%/design.json: $(ROOT)/host_design/examples/%.toml $(TOOL_SRCS) $(VENV)/.stamp
	$(PY) -m host_design design $< --out $(@D)

# `make live`, `make spy` and `make demo` may run side by side: their build
# steps hold one lock, so the second waits for the first and then finds
# everything built instead of writing the same files at the same time.
LOCKED := mkdir -p $(BUILD) && flock $(BUILD)/.build.lock

lint: deps
	$(VENV)/bin/ruff check host_design harness tests
	$(VENV)/bin/ruff format --check host_design harness tests

test: deps
	$(MAKE) -j$(JOBS) -C tests/firmware test
	$(MAKE) -C firmware cross
	$(MAKE) lint
	$(PY) -m pytest -q tests/host_design
	$(MAKE) designs
	$(MAKE) -j$(JOBS) -C harness all
	$(MAKE) -j$(JOBS) -C harness fuzz-replay
	$(PY) -m pytest -q tests/harness

demo: deps
	@$(LOCKED) $(MAKE) --no-print-directory designs
	@$(LOCKED) $(MAKE) --no-print-directory -j$(JOBS) -C harness all
	$(MAKE) -C harness demo
	@echo
	@echo "demo: design reports  build/design/paper/report.md, build/design/multinode/report.md (each opens with its issued certificate)"
	@echo "demo: conservatism    build/design/paper/conservatism.png, build/design/multinode/conservatism.png"
	@echo "demo: harness results build/demo/ (paper_inputs.png, paper_noise.png, multinode_diss.png, summary.md, summary.json)"

bench: deps designs
	$(MAKE) -C firmware bench
	$(PY) -m host_design.bench
	$(MAKE) -C harness bench
	$(PY) -m spo_harness.campaign_bench

# Campaigns of harness runs on Dask (docs/harness.md, "Campaigns"); results in
# build/campaigns/<name>/.
CAMPAIGN ?= $(sort $(wildcard harness/campaigns/*.toml))

campaign: designs
	$(MAKE) -j$(JOBS) -C harness all
	@for c in $(CAMPAIGN); do echo "campaign: $$c"; $(PY) -m spo_harness.campaign "$$c"; done

# 24 h of simulated time per design and build (several minutes); not part of `make test`.
soak: designs
	$(MAKE) -j$(JOBS) -C harness all
	$(MAKE) -C harness soak

# Fuzzing needs clang's libFuzzer runtime; it is not part of `make test`.
FUZZ_PACKAGES := clang libclang-rt-14-dev

fuzz: deps designs
	@$(MAKE) --no-print-directory deps-apt APT_PACKAGES="$(FUZZ_PACKAGES)"
	$(MAKE) -C firmware fuzz
	$(MAKE) -C harness fuzz

live: deps
	@$(LOCKED) $(MAKE) --no-print-directory designs
	@$(LOCKED) $(MAKE) --no-print-directory -j$(JOBS) -C harness all
	$(MAKE) -C harness live

spy: deps
	@$(LOCKED) $(MAKE) --no-print-directory -C harness jar
	$(MAKE) -C harness spy

clean:
	rm -rf $(BUILD)
