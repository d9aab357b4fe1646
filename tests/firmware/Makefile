# Firmware unit tests (CMocka): every test binary is built for
#   {float32, fixed point} x {port-hook path (-std=c99), C11 atomics (-std=c11)}
# plainly and under -fsanitize=address,undefined -fno-sanitize-recover=all,
# and run; test_spo (with its two-thread SPSC test) also under ThreadSanitizer
# for the C11-atomics path (the port-hook path uses volatile, which TSan cannot
# reason about). test_isr (deterministic interrupt interleavings, which
# instruments SPO_PORT_BARRIER) runs on the port-hook variants only.
# `make -C tests/firmware test` exits non-zero on any failure.
SHELL       := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
HERE        := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
ROOT        ?= $(abspath $(HERE)/../..)
BUILD       ?= $(ROOT)/build
include $(ROOT)/firmware/spo.mk
include $(ROOT)/mk/quiet.mk

CC          ?= cc
# Line tables only (-g1): sanitizer reports and backtraces still name file and
# line, and the library compiles a third faster than with full debug
# information, in each of its 26 builds here (DEBUG=-g for a debugger session).
DEBUG       ?= -g1
CXX         ?= c++
OUT         := $(BUILD)/tests/firmware
TESTS       := test_spo test_paper_run test_arith test_property test_fuzz_replay test_flow test_abi
SAN         := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
# numeric build, atomics path, sanitizers
VARIANTS    := f32-c99 q-c99 f32-c11 q-c11 f32-c99-san q-c99-san f32-c11-san q-c11-san
TSAN_VARIANTS := f32-c11-tsan q-c11-tsan
# test_isr instruments SPO_PORT_BARRIER(), so it exists only on the port-hook path
PORT_VARIANTS := $(foreach v,$(VARIANTS),$(if $(findstring c99,$(v)),$(v),))
# test_property also at the queue-length limits: 2 slots, and 128 (the most the
# byte-wide ring indices allow)
QLEN_VARIANTS := f32-c99-ql2 q-c99-ql2 f32-c11-ql128 q-c99-ql128

num_flags   = $(if $(findstring q-,$(1)),-DSPO_FIXED=1,)
std_lib     = $(if $(findstring c11,$(1)),-std=c11 -DSPO_USE_C11_ATOMICS=1,-std=c99 -DSPO_USE_C11_ATOMICS=0)
std_test    = $(if $(findstring c11,$(1)),-std=gnu11 -DSPO_USE_C11_ATOMICS=1,-std=gnu11 -DSPO_USE_C11_ATOMICS=0)
ql_flags    = $(if $(findstring -ql128,$(1)),-DSPO_QUEUE_LEN=128u,$(if $(findstring -ql2,$(1)),-DSPO_QUEUE_LEN=2u,))
san_flags   = $(if $(findstring -tsan,$(1)),-fsanitize=thread,$(if $(findstring -san,$(1)),$(SAN),))

# Every (variant, binary) pair runs as its own target, so that `make -j`
# runs them side by side; a binary's output is kept in <binary>.log and
# printed only when it fails.
RUNS := $(foreach v,$(VARIANTS),$(foreach t,$(TESTS),$(v)/$(t))) \
        $(foreach v,$(QLEN_VARIANTS),$(v)/test_property) \
        $(foreach v,$(PORT_VARIANTS),$(v)/test_isr) \
        $(foreach v,$(TSAN_VARIANTS),$(v)/test_spo)

.PHONY: test build clean long $(addprefix run/,$(RUNS))
test: $(addprefix run/,$(RUNS))
	@echo "firmware tests: $(words $(RUNS)) runs passed ($(words $(TESTS)) binaries x $(words $(VARIANTS)) variants, test_property x $(words $(QLEN_VARIANTS)) queue lengths, test_isr x $(words $(PORT_VARIANTS)) port-hook variants, test_spo x $(words $(TSAN_VARIANTS)) TSan variants)"

$(addprefix run/,$(RUNS)): run/%: $(OUT)/%
	$(Q)"$<" > "$<.log" 2>&1 || { cat "$<.log"; echo "FAILED: $(notdir $*) [$(patsubst %/,%,$(dir $*))]"; exit 1; }

build: $(foreach v,$(VARIANTS),$(foreach t,$(TESTS),$(OUT)/$(v)/$(t))) \
       $(foreach v,$(TSAN_VARIANTS),$(OUT)/$(v)/test_spo) \
       $(foreach v,$(PORT_VARIANTS),$(OUT)/$(v)/test_isr) \
       $(foreach v,$(QLEN_VARIANTS),$(OUT)/$(v)/test_property)

define variant_rules
$(OUT)/$(1)/spo.o: $(SPO_SRCS) $(SPO_HDRS)
	@mkdir -p $$(@D)
	$(Q)$(CC) $(call std_lib,$(1)) $(SPO_WARN) -O1 $(DEBUG) $(call num_flags,$(1)) $(call san_flags,$(1)) \
	  $(call ql_flags,$(1)) -I$(SPO_INC) -c $(SPO_SRCS) -o $$@

$(OUT)/$(1)/%.o: $(HERE)/%.c $(HERE)/spo_test_util.h $(HERE)/paper_config.h $(HERE)/isr_hook.h \
                 $(HERE)/exact_ref.h $(SPO_HDRS)
	@mkdir -p $$(@D)
	$(Q)$(CC) $(call std_test,$(1)) -Wall -Wextra -Wshadow -Werror -O1 $(DEBUG) $(call num_flags,$(1)) \
	  $(call san_flags,$(1)) $(call ql_flags,$(1)) -DSPO_TEST_VARIANT='"$(1)"' -I$(SPO_INC) -I$(SPO_DIR)/src -I$(HERE) \
	  -c $$< -o $$@

$(OUT)/$(1)/layout_cxx.o: $(HERE)/layout_cxx.cpp $(SPO_HDRS)
	@mkdir -p $$(@D)
	$(Q)$(CXX) -std=c++17 -Wall -Wextra -Wpedantic -Wshadow -Werror -O1 $(call num_flags,$(1)) \
	  $(call san_flags,$(1)) -I$(SPO_INC) -c $$< -o $$@

$(OUT)/$(1)/test_spo: $(OUT)/$(1)/test_spo.o $(OUT)/$(1)/paper_config.o $(OUT)/$(1)/spo.o \
                      $(OUT)/$(1)/layout_cxx.o
	$(Q)$(CXX) $(call san_flags,$(1)) $$^ -lcmocka -lm -pthread -o $$@

$(OUT)/$(1)/test_paper_run: $(OUT)/$(1)/test_paper_run.o $(OUT)/$(1)/exact_ref.o $(OUT)/$(1)/paper_config.o $(OUT)/$(1)/spo.o
	$(Q)$(CC) $(call san_flags,$(1)) $$^ -lcmocka -lm -o $$@

$(OUT)/$(1)/test_flow: $(OUT)/$(1)/test_flow.o $(OUT)/$(1)/exact_ref.o $(OUT)/$(1)/paper_config.o $(OUT)/$(1)/spo.o
	$(Q)$(CC) $(call san_flags,$(1)) $$^ -lcmocka -lm -o $$@

# A configuration compiled with other settings than the library (capacities,
# numeric backend) linked with it: spo_init must refuse it (SPO_ERR_ABI).
$(OUT)/$(1)/abi_cfg_nodes.o: $(HERE)/abi_cfg.c $(SPO_HDRS)
	@mkdir -p $$(@D)
	$(Q)$(CC) $(call std_test,$(1)) -Wall -Wextra -Werror -O1 $(call num_flags,$(1)) $(call san_flags,$(1)) \
	  -DSPO_MAX_NODES=8u -DABI_CFG_NAME=abi_cfg_other_nodes -I$(SPO_INC) -c $$< -o $$@

$(OUT)/$(1)/abi_cfg_backend.o: $(HERE)/abi_cfg.c $(SPO_HDRS)
	@mkdir -p $$(@D)
	$(Q)$(CC) $(call std_test,$(1)) -Wall -Wextra -Werror -O1 $(if $(findstring q-,$(1)),,-DSPO_FIXED=1) \
	  $(call san_flags,$(1)) -DABI_CFG_NAME=abi_cfg_other_backend -I$(SPO_INC) -c $$< -o $$@

$(OUT)/$(1)/abi_cfg_same.o: $(HERE)/abi_cfg.c $(SPO_HDRS)
	@mkdir -p $$(@D)
	$(Q)$(CC) $(call std_test,$(1)) -Wall -Wextra -Werror -O1 $(call num_flags,$(1)) $(call san_flags,$(1)) \
	  -DABI_CFG_NAME=abi_cfg_same -I$(SPO_INC) -c $$< -o $$@

$(OUT)/$(1)/test_abi: $(OUT)/$(1)/test_abi.o $(OUT)/$(1)/abi_cfg_nodes.o $(OUT)/$(1)/abi_cfg_backend.o \
                      $(OUT)/$(1)/abi_cfg_same.o $(OUT)/$(1)/spo.o
	$(Q)$(CC) $(call san_flags,$(1)) $$^ -lcmocka -lm -o $$@

$(OUT)/$(1)/test_arith: $(OUT)/$(1)/test_arith.o
	$(Q)$(CC) $(call san_flags,$(1)) $$^ -lcmocka -lm -o $$@

$(OUT)/$(1)/test_property: $(OUT)/$(1)/test_property.o $(OUT)/$(1)/exact_ref.o $(OUT)/$(1)/spo.o
	$(Q)$(CC) $(call san_flags,$(1)) $$^ -lcmocka -lm -o $$@

# the libFuzzer target's entry point, built by the test compiler
$(OUT)/$(1)/fuzz_spo.o: $(SPO_DIR)/fuzz/fuzz_spo.c $(HERE)/exact_ref.h $(SPO_HDRS)
	@mkdir -p $$(@D)
	$(Q)$(CC) $(call std_lib,$(1)) $(SPO_WARN) -O1 $(DEBUG) $(call num_flags,$(1)) $(call san_flags,$(1)) \
	  $(call ql_flags,$(1)) -I$(SPO_INC) -I$(HERE) -c $$< -o $$@

$(OUT)/$(1)/test_fuzz_replay: $(OUT)/$(1)/test_fuzz_replay.o $(OUT)/$(1)/fuzz_spo.o $(OUT)/$(1)/exact_ref.o $(OUT)/$(1)/spo.o
	$(Q)$(CC) $(call san_flags,$(1)) $$^ -lcmocka -lm -o $$@

# the library with every port barrier and shared access calling the test's interrupt hook
$(OUT)/$(1)/spo_isr.o: $(SPO_SRCS) $(SPO_HDRS) $(HERE)/isr_hook.h
	@mkdir -p $$(@D)
	$(Q)$(CC) $(call std_lib,$(1)) $(SPO_WARN) -O1 $(DEBUG) $(call num_flags,$(1)) $(call san_flags,$(1)) \
	  '-DSPO_PORT_BARRIER()=spo_test_isr_hook()' '-DSPO_PORT_ACCESS_HOOK()=spo_test_isr_hook()' -include $(HERE)/isr_hook.h \
	  -I$(SPO_INC) -c $(SPO_SRCS) -o $$@

$(OUT)/$(1)/test_isr: $(OUT)/$(1)/test_isr.o $(OUT)/$(1)/paper_config.o $(OUT)/$(1)/spo_isr.o
	$(Q)$(CC) $(call san_flags,$(1)) $$^ -lcmocka -lm -o $$@
endef
$(foreach v,$(VARIANTS) $(TSAN_VARIANTS) $(QLEN_VARIANTS),$(eval $(call variant_rules,$(v))))

# The paper run for 2 h across the timer wrap, both flows, both backends
# (not in `make test`: about a minute; `make -C firmware bench` runs it).
LONG_VARIANTS := f32-c99 q-c99
long: $(foreach v,$(LONG_VARIANTS),$(OUT)/$(v)/test_paper_run_long)
	@for v in $(LONG_VARIANTS); do "$(OUT)/$$v/test_paper_run_long" || exit 1; done

$(OUT)/%/test_paper_run_long.o: $(HERE)/test_paper_run.c $(HERE)/spo_test_util.h $(HERE)/paper_config.h \
                                $(HERE)/exact_ref.h $(SPO_HDRS)
	@mkdir -p $(@D)
	$(Q)$(CC) $(call std_test,$*) -Wall -Wextra -Wshadow -Werror -O2 $(DEBUG) $(call num_flags,$*) -DLONG_RUN \
	  -DSPO_TEST_VARIANT='"$*-long"' -I$(SPO_INC) -I$(SPO_DIR)/src -I$(HERE) -c $< -o $@

$(OUT)/%/test_paper_run_long: $(OUT)/%/test_paper_run_long.o $(OUT)/%/exact_ref.o $(OUT)/%/paper_config.o $(OUT)/%/spo.o
	$(Q)$(CC) $^ -lcmocka -lm -o $@

clean:
	$(Q)rm -rf $(OUT)
