# spo firmware library — variables for other Makefiles.
#   include $(ROOT)/firmware/spo.mk
# then compile against $(SPO_INC) with $(SPO_WARN), either from source
# ($(SPO_SRCS), add -DSPO_FIXED=1 for fixed point) or by linking the host
# archives $(SPO_LIB_F32) / $(SPO_LIB_Q) built by `make -C firmware lib`.
SPO_DIR     := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
ROOT        ?= $(abspath $(SPO_DIR)/..)
BUILD       ?= $(ROOT)/build
SPO_INC     := $(SPO_DIR)/include
SPO_SRCS    := $(SPO_DIR)/src/spo.c
# spo.c is the library's one translation unit; it includes SPO_PARTS, so an object
# of it depends on them as on SPO_HDRS.
SPO_PARTS   := $(addprefix $(SPO_DIR)/src/,spo_common.c spo_queue.c spo_flow.c spo_config.c)
SPO_HDRS    := $(SPO_INC)/spo/spo.h $(SPO_INC)/spo/spo_scalar.h $(SPO_PARTS) \
               $(addprefix $(SPO_DIR)/src/,spo_arith.h spo_arith_q.h spo_arith_f32.h spo_port.h)
SPO_WARN    := -Wall -Wextra -Wpedantic -Wconversion -Wshadow -Werror
SPO_STD     := -std=c99
SPO_LIB_F32 := $(BUILD)/firmware/host/libspo_f32.a
SPO_LIB_Q   := $(BUILD)/firmware/host/libspo_q.a
