# spo harness: LCM types, the C++17 harness binaries (one per design and
# firmware build), the demo, live runs and lcm-spy.
#   make -C harness all    lcm-gen (C, C++, Python, Java) + 4 binaries
#   make -C harness demo   the paper's two scenarios -> build/demo/
#   make -C harness live   a live run over UDP multicast (ttl=0), wall-clock paced
#   make -C harness spy    lcm-spy with the generated Java types
#   make -C harness bench  real-time factors of full-record and summary runs
#   make -C harness soak   24 h simulated on both designs across 21 timer wraps -> build/soak/
#   make -C harness fuzz-replay / fuzz   the datagram fuzz target (harness/fuzz.mk)
# Needs the designs first: `make designs` at the top level.
SHELL       := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
HARNESS_DIR := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
ROOT        ?= $(abspath $(HARNESS_DIR)/..)
BUILD       ?= $(ROOT)/build
VENV        ?= $(ROOT)/.venv
PY          ?= $(VENV)/bin/python
include $(ROOT)/firmware/spo.mk
include $(ROOT)/mk/quiet.mk

# LCM from the PyPI package in the venv (headers, liblcm, lcm-gen, jars),
# found without running anything, so that reading this Makefile (make -n,
# make clean) needs no venv; the targets that need lcm-gen check for it.
LCM_SP      := $(firstword $(wildcard $(VENV)/lib/python3*/site-packages))
LCM_INC     := $(LCM_SP)/include
LCM_LIBDIR  := $(LCM_SP)/lib
LCM_GEN     := $(LCM_SP)/bin/lcm-gen
LCM_JAR     := $(LCM_SP)/share/java/lcm.jar
LCM_SPY     := $(LCM_SP)/bin/lcm-spy
NEED_LCM     = @[ -x "$(LCM_GEN)" ] || { echo "harness: no lcm-gen under the venv at $(VENV) (PyPI package lcm); run \`make deps\` at the top level" >&2; exit 2; }

DESIGN_ROOT ?= $(BUILD)/design
DESIGNS     := paper multinode
HB          := $(BUILD)/harness
GEN         := $(HB)/lcmgen
BIN         := $(HB)/bin
OBJ         := $(HB)/obj
TYPES       := $(wildcard $(HARNESS_DIR)/lcmtypes/*.lcm)
TYPE_NAMES  := $(basename $(notdir $(TYPES)))

CXX         ?= g++
CC          ?= cc
# Line tables only (-g1): backtraces and sanitizer reports name file and line,
# and the Eigen-heavy sources compile a third faster than with full debug
# information (DEBUG=-g for a debugger session).
DEBUG       ?= -g1
CXXFLAGS    := -std=c++17 -O2 $(DEBUG) -Wall -Wextra -Wpedantic -Wshadow -Werror
CPPFLAGS    := -I$(HARNESS_DIR)/src -I$(GEN)/cpp -isystem /usr/include/eigen3 -isystem $(LCM_INC)
LDLIBS      := -L$(LCM_LIBDIR) -llcm -Wl,-rpath,$(LCM_LIBDIR) -lcrypto

# Every source in src/ is built once, except design_model.cpp (per design: the
# compiled-in design spo_model.h and the path of its design.json) and the
# fw_*.cpp files that include spo.h (per design and firmware build). None of
# these parses Eigen (basics.hpp, model_table.hpp): a design's own objects
# compile in about a second, so that a new design's binary links quickly
# against the common objects.
ALL_SRCS    := $(basename $(notdir $(wildcard $(HARNESS_DIR)/src/*.cpp)))
FW_SRCS     := $(filter fw_%,$(ALL_SRCS))
COMMON_SRCS := $(filter-out design_model fw_%,$(ALL_SRCS))
# The common sources in two groups: the command side (the command line, the
# commands, and the datagram path the fuzz replay instruments: errors, LCM
# decoding, the observer role) and the simulation side (everything else).
CMD_SRCS    := $(filter main cli cmd_% errors lcm_io role_observer,$(COMMON_SRCS))
SIM_SRCS    := $(filter-out $(CMD_SRCS),$(COMMON_SRCS))
# Each group compiles as one translation unit (a unity build): nearly every
# source includes Eigen and nlohmann/json, and parsing and instantiating them
# once per group instead of once per file halves the build's CPU time (83 s ->
# about 40 s), which is most of a fresh `make test`'s build. UNITY=0 compiles
# file by file, for the edit-compile loop on one source.
UNITY       ?= 1
ifeq ($(UNITY),1)
SIM_OBJS    := $(OBJ)/common/unity_sim.o
CMD_OBJS    := $(OBJ)/common/unity_cmd.o
else
SIM_OBJS    := $(addprefix $(OBJ)/common/,$(addsuffix .o,$(SIM_SRCS)))
CMD_OBJS    := $(addprefix $(OBJ)/common/,$(addsuffix .o,$(CMD_SRCS)))
endif
COMMON_OBJS := $(SIM_OBJS) $(CMD_OBJS)
VARIANTS    := $(foreach d,$(DESIGNS),$(d)-f32 $(d)-q)
BINS        := $(addprefix $(BIN)/spo-harness-,$(VARIANTS))
STAMP       := $(GEN)/.stamp
JAR         := $(HB)/java/spo_lcm_types.jar
URL         ?= udpm://239.255.76.67:7667?ttl=0
SPEED       ?= 1
LIVE_SCENARIO ?= $(HARNESS_DIR)/scenarios/live.toml
LIVE_CASE   ?= u_ramp

.PHONY: all lcmtypes common firmware bins demo live spy jar bench soak clean
all: lcmtypes bins $(GEN)/c/libspo_lcmtypes_c.a

# The objects no design changes: `make test` builds them while the designs
# are being computed.
common: $(COMMON_OBJS)

firmware:
	$(MAKE) -C $(ROOT)/firmware lib

# --- generated LCM code (never committed) ---------------------------------
# Generated into a fresh directory, then renamed into place: a reader never
# sees a half-generated tree.
lcmtypes: $(STAMP)
$(STAMP): $(TYPES)
	$(NEED_LCM)
	@mkdir -p $(HB) && tmp="$$(mktemp -d $(HB)/.lcmgen.XXXXXX)" && \
	mkdir -p $$tmp/c $$tmp/cpp $$tmp/python $$tmp/java && \
	$(LCM_GEN) -c --c-cpath $$tmp/c --c-hpath $$tmp/c $(TYPES) && \
	$(LCM_GEN) -x --cpp-std c++11 --cpp-hpath $$tmp/cpp $(TYPES) && \
	$(LCM_GEN) -p --ppath $$tmp/python $(TYPES) && \
	$(LCM_GEN) -j --jpath $$tmp/java $(TYPES) && \
	touch $$tmp/.stamp && chmod 755 $$tmp && rm -rf $(GEN).old && \
	{ [ ! -d $(GEN) ] || mv $(GEN) $(GEN).old; } && mv $$tmp $(GEN) && rm -rf $(GEN).old

# The C bindings are built too, so that a C consumer (e.g. a board-side
# bridge) is known to compile.
$(GEN)/c/libspo_lcmtypes_c.a: $(STAMP)
	$(Q)cd $(GEN)/c && for f in *.c; do $(CC) -std=c99 -O2 -Wall -Werror -isystem $(LCM_INC) -c $$f -o $${f%.c}.o; done
	$(Q)rm -f $@ && ar rcs $@ $(GEN)/c/*.o

# --- harness binaries ------------------------------------------------------
bins: $(BINS)

# Header dependencies come from the compiler (-MMD); the generated LCM
# headers must exist before any object is compiled (order-only).
DEPFLAGS    := -MMD -MP
$(OBJ)/common/%.o: $(HARNESS_DIR)/src/%.cpp | $(STAMP)
	@mkdir -p $(@D)
	$(Q)$(CXX) $(CPPFLAGS) $(CXXFLAGS) $(DEPFLAGS) -c $< -o $@

# A unity source is rewritten only when its list of sources changes; the
# sources it includes are in its .d file.
define unity
$(OBJ)/common/unity_$(1).cpp: FORCE
	@mkdir -p $$(@D)
	@printf '%s\n' $(foreach s,$(2),'#include "$(HARNESS_DIR)/src/$(s).cpp"') > $$@.tmp
	@if cmp -s $$@.tmp $$@; then rm $$@.tmp; else mv $$@.tmp $$@; fi
$(OBJ)/common/unity_$(1).o: $(OBJ)/common/unity_$(1).cpp | $(STAMP)
	$(Q)$(CXX) $(CPPFLAGS) $(CXXFLAGS) $(DEPFLAGS) -c $$< -o $$@
endef
$(eval $(call unity,sim,$(SIM_SRCS)))
$(eval $(call unity,cmd,$(CMD_SRCS)))

# The path of a design's design.json is compiled into its design_model.o; the file
# below holds the DESIGN_ROOT that object was built with and is rewritten only
# when it changes, so that building the same design name from another
# DESIGN_ROOT (as campaigns and tests do) rebuilds exactly that object.
FORCE:
.PHONY: FORCE
define design_obj
$(OBJ)/$(1)/design_root: FORCE
	@mkdir -p $$(@D)
	@[ "$$$$(cat $$@ 2>/dev/null)" = "$(DESIGN_ROOT)" ] || echo "$(DESIGN_ROOT)" > $$@

$(OBJ)/$(1)/design_model.o: $(HARNESS_DIR)/src/design_model.cpp $(DESIGN_ROOT)/$(1)/harness/spo_model.h $(OBJ)/$(1)/design_root | $(STAMP)
	@mkdir -p $$(@D)
	$(Q)$(CXX) $(CPPFLAGS) $(CXXFLAGS) $(DEPFLAGS) -I$(DESIGN_ROOT)/$(1)/harness \
	  -DSPO_HARNESS_DESIGN_JSON='"$(DESIGN_ROOT)/$(1)/design.json"' -c $$< -o $$@
endef
$(foreach d,$(DESIGNS),$(eval $(call design_obj,$(d))))

define variant
$(OBJ)/$(1)-$(2)/fw_%.o: $(HARNESS_DIR)/src/fw_%.cpp $(DESIGN_ROOT)/$(1)/firmware/spo_design.h | $(STAMP)
	@mkdir -p $$(@D)
	$(Q)$(CXX) $(CPPFLAGS) $(CXXFLAGS) $(DEPFLAGS) $(3) -I$(SPO_INC) -I$(DESIGN_ROOT)/$(1)/firmware -c $$< -o $$@

$(OBJ)/$(1)-$(2)/spo_design.o: $(DESIGN_ROOT)/$(1)/firmware/spo_design.c $(DESIGN_ROOT)/$(1)/firmware/spo_design.h
	@mkdir -p $$(@D)
	$(Q)$(CC) $(SPO_STD) -O2 -Wall -Wextra -Werror $(DEPFLAGS) $(3) -I$(SPO_INC) -I$(DESIGN_ROOT)/$(1)/firmware -c $$< -o $$@

$(BIN)/spo-harness-$(1)-$(2): $(COMMON_OBJS) $(OBJ)/$(1)/design_model.o $(addprefix $(OBJ)/$(1)-$(2)/,$(addsuffix .o,$(FW_SRCS))) $(OBJ)/$(1)-$(2)/spo_design.o $(4)
	@mkdir -p $$(@D)
	$(Q)$(CXX) $$(filter %.o,$$^) $(4) $(LDLIBS) -o $$@
endef
$(foreach d,$(DESIGNS),$(eval $(call variant,$(d),f32,,$(SPO_LIB_F32))))
$(foreach d,$(DESIGNS),$(eval $(call variant,$(d),q,-DSPO_FIXED=1,$(SPO_LIB_Q))))

-include $(wildcard $(OBJ)/*/*.d $(OBJ)/*/*/*.d)

# A missing design is the design tool's to make; say so instead of "No rule".
$(DESIGN_ROOT)/%/firmware/spo_design.h $(DESIGN_ROOT)/%/firmware/spo_design.c $(DESIGN_ROOT)/%/harness/spo_model.h:
	@echo "harness: $@ is missing; run \`make designs\` at the top level first" >&2; exit 2

# The firmware archives come from the firmware Makefile, asked only when a
# firmware source is newer than them (so the binaries are not relinked for
# nothing).
$(SPO_LIB_F32) $(SPO_LIB_Q) &: $(SPO_SRCS) $(SPO_HDRS) $(ROOT)/firmware/Makefile $(ROOT)/firmware/spo.mk
	$(Q)$(MAKE) -C $(ROOT)/firmware lib

include $(HARNESS_DIR)/fuzz.mk

# --- demo, live, spy ------------------------------------------------------
demo: all
	@$(PY) -m spo_harness.demo --bin-dir $(BIN) --out $(BUILD)/demo \
	    --diss $(HARNESS_DIR)/scenarios/multinode.toml \
	    $(HARNESS_DIR)/scenarios/paper_inputs.toml $(HARNESS_DIR)/scenarios/paper_noise.toml

live: $(BIN)/spo-harness-paper-f32
	@$(PY) -m spo_harness.live --bin $(BIN)/spo-harness-paper-f32 --scenario $(LIVE_SCENARIO) \
	    --case $(LIVE_CASE) --url '$(URL)' --speed $(SPEED) --out $(BUILD)/live

bench: all
	@$(PY) -m spo_harness.bench --bin-dir $(BIN)

soak: all
	@$(PY) -m spo_harness.soak --bin-dir $(BIN) --out $(BUILD)/soak

jar: $(JAR)
$(JAR): $(STAMP)
	@command -v javac >/dev/null || $(MAKE) --no-print-directory -C $(ROOT) deps-apt \
	  APT_PACKAGES=default-jdk-headless
	@rm -rf $(HB)/java/classes && mkdir -p $(HB)/java/classes
	$(Q)javac --release 8 -nowarn -cp $(LCM_JAR) -d $(HB)/java/classes $(GEN)/java/spo_lcm/*.java
	$(Q)jar cf $@ -C $(HB)/java/classes .

# lcm-spy opens a window: it needs the JRE's X11 toolkit (libawt_xawt.so,
# Debian default-jre), which the headless JDK lacks.
spy: $(JAR)
	@jhome="$$(dirname "$$(dirname "$$(readlink -f "$$(command -v java)")")")"; \
	if ! ls "$$jhome"/lib/libawt_xawt.so >/dev/null 2>&1; then \
	  $(MAKE) --no-print-directory -C $(ROOT) deps-apt APT_PACKAGES=default-jre; fi
	@echo "spy: lcm-spy on $(URL) with $(JAR)"
	@CLASSPATH=$(JAR):$(LCM_JAR) $(LCM_SPY) -l '$(URL)'

clean:
	$(Q)rm -rf $(HB) $(BUILD)/demo $(BUILD)/live $(BUILD)/soak
