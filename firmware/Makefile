# spo firmware: host libraries, Cortex-M cross builds, benchmarks.
#   make -C firmware lib     host static libraries (float32 and fixed point)
#   make -C firmware cross   Cortex-M4F float / Cortex-M0+ fixed, -O2 and -Os
#   make -C firmware bench   instruction counts (unicorn) and footprint
#   make -C firmware fuzz    libFuzzer target (clang), not part of make test
SHELL       := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
include $(abspath $(dir $(lastword $(MAKEFILE_LIST))))/spo.mk
include $(ROOT)/mk/quiet.mk
PY          ?= $(ROOT)/.venv/bin/python

HOST_DIR    := $(BUILD)/firmware/host
CC          ?= cc
HOST_CFLAGS := $(SPO_STD) $(SPO_WARN) -O2 -g -I$(SPO_INC)

.PHONY: lib cross bench fuzz clean
lib: $(SPO_LIB_F32) $(SPO_LIB_Q)

$(HOST_DIR)/spo_f32.o: $(SPO_SRCS) $(SPO_HDRS)
	@mkdir -p $(@D)
	$(Q)$(CC) $(HOST_CFLAGS) -c $(SPO_SRCS) -o $@

$(HOST_DIR)/spo_q.o: $(SPO_SRCS) $(SPO_HDRS)
	@mkdir -p $(@D)
	$(Q)$(CC) $(HOST_CFLAGS) -DSPO_FIXED=1 -c $(SPO_SRCS) -o $@

$(SPO_LIB_F32): $(HOST_DIR)/spo_f32.o
	$(Q)rm -f $@ && ar rcs $@ $^

$(SPO_LIB_Q): $(HOST_DIR)/spo_q.o
	$(Q)rm -f $@ && ar rcs $@ $^

include $(SPO_DIR)/cross.mk
include $(SPO_DIR)/bench.mk
include $(SPO_DIR)/fuzz.mk
include $(SPO_DIR)/targets/targets.mk

clean:
	$(Q)rm -rf $(BUILD)/firmware
