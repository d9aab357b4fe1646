# Cortex-M cross builds (included by firmware/Makefile).
#   m4f-f32-{O2,Os}: float32 build for Cortex-M4F (hard float, FPv4-SP)
#   m0p-q-{O2,Os}:   fixed-point build for Cortex-M0+ (no FPU), checked FP-free
# plus the example firmware (examples/) linked for the M4F with newlib nano.
ARM_PREFIX  ?= arm-none-eabi-
ARM_CC      := $(ARM_PREFIX)gcc
ARM_SIZE    := $(ARM_PREFIX)size
ARM_OBJDUMP := $(ARM_PREFIX)objdump
ARM_NM      := $(ARM_PREFIX)nm
ARM_AR      := $(ARM_PREFIX)ar
CROSS_DIR   := $(BUILD)/firmware/cross
CPU_M4F     := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
CPU_M0P     := -mcpu=cortex-m0plus -mthumb
ARM_COMMON  := $(SPO_STD) $(SPO_WARN) -ffunction-sections -fdata-sections -ffreestanding -g
CROSS_CFGS  := m4f-f32-O2 m4f-f32-Os m0p-q-O2 m0p-q-Os

cross_cpu   = $(if $(findstring m4f,$(1)),$(CPU_M4F),$(CPU_M0P))
cross_num   = $(if $(findstring -q-,$(1)),-DSPO_FIXED=1,)
cross_opt   = -$(lastword $(subst -, ,$(1)))

EX_DIR      := $(SPO_DIR)/examples
EX_ELF      := $(CROSS_DIR)/example-m4f-f32.elf
EX_ELF_M0P  := $(CROSS_DIR)/example-m0p-q.elf
EX_SRCS     := $(EX_DIR)/example_main.c $(EX_DIR)/example_config.c $(EX_DIR)/startup_cm.c
EX_LD       := $(EX_DIR)/cortex_m.ld
CHECK_FP    := $(SPO_DIR)/tools/check_no_fp.sh

.PHONY: cross cross-objs cross-check-fp
cross: cross-objs cross-check-fp cross-check-asm $(EX_ELF) $(EX_ELF_M0P)
	@echo "== library object per cross build (arm-none-eabi-size)"
	@printf '%-12s %s\n' build "   text	   data	    bss	    dec	    hex	filename"
	@for c in $(CROSS_CFGS); do printf '%-12s ' $$c; $(ARM_SIZE) $(CROSS_DIR)/$$c/spo.o | tail -1; done
	@# no static mutable state: data and bss of the library must be empty
	@for c in $(CROSS_CFGS); do $(ARM_SIZE) $(CROSS_DIR)/$$c/spo.o | awk -v c=$$c \
	  'NR==2 && ($$2 != 0 || $$3 != 0) {print "cross: " c "/spo.o has static data (data " $$2 ", bss " $$3 ")" > "/dev/stderr"; exit 1}'; done
	@echo "== example firmware: M4F float32 and M0+ fixed point, -Os, newlib nano"
	@$(ARM_SIZE) $(EX_ELF) $(EX_ELF_M0P)
	@$(CHECK_FP) $(ARM_OBJDUMP) $(ARM_NM) $(CROSS_DIR)/example-m0p-q.o

cross-objs: $(foreach c,$(CROSS_CFGS),$(CROSS_DIR)/$(c)/libspo.a)

define cross_rules
$(CROSS_DIR)/$(1)/spo.o: $(SPO_SRCS) $(SPO_HDRS)
	@mkdir -p $$(@D)
	$(Q)$(ARM_CC) $(call cross_cpu,$(1)) $(call cross_opt,$(1)) $(call cross_num,$(1)) $(ARM_COMMON) \
	  -I$(SPO_INC) -c $(SPO_SRCS) -o $$@

$(CROSS_DIR)/$(1)/libspo.a: $(CROSS_DIR)/$(1)/spo.o
	$(Q)rm -f $$@ && $(ARM_AR) rcs $$@ $$^
endef
$(foreach c,$(CROSS_CFGS),$(eval $(call cross_rules,$(c))))

# The fixed-point objects must be free of floating point. The canary (a
# float function built the same way) must be caught, or the check is void.
cross-check-fp: $(CROSS_DIR)/m0p-q-O2/spo.o $(CROSS_DIR)/m0p-q-Os/spo.o
	@$(ARM_CC) $(CPU_M0P) -O2 -c $(SPO_DIR)/tools/fp_canary.c -o $(CROSS_DIR)/fp_canary.o
	@if $(CHECK_FP) $(ARM_OBJDUMP) $(ARM_NM) $(CROSS_DIR)/fp_canary.o >/dev/null 2>&1; then \
	  echo "check_no_fp: canary with floating point was NOT detected" >&2; exit 1; fi
	@$(CHECK_FP) $(ARM_OBJDUMP) $(ARM_NM) $^

$(EX_ELF): $(EX_SRCS) $(EX_LD) $(CROSS_DIR)/m4f-f32-Os/libspo.a
	@mkdir -p $(@D)
	$(Q)$(ARM_CC) $(CPU_M4F) -Os $(ARM_COMMON) -I$(SPO_INC) $(EX_SRCS) \
	  -L$(CROSS_DIR)/m4f-f32-Os -lspo --specs=nano.specs --specs=nosys.specs -nostartfiles \
	  -T$(EX_LD) -Wl,--gc-sections -Wl,-Map=$(@:.elf=.map) -o $@

# The same example for the M0+ in fixed point; its objects are checked too.
$(CROSS_DIR)/example-m0p-q.o: $(EX_SRCS) $(SPO_HDRS)
	@mkdir -p $(@D)
	$(Q)$(ARM_CC) $(CPU_M0P) -Os -DSPO_FIXED=1 $(ARM_COMMON) -I$(SPO_INC) -r -nostdlib $(EX_SRCS) -o $@

$(EX_ELF_M0P): $(CROSS_DIR)/example-m0p-q.o $(EX_LD) $(CROSS_DIR)/m0p-q-Os/libspo.a
	$(Q)$(ARM_CC) $(CPU_M0P) -Os $(CROSS_DIR)/example-m0p-q.o \
	  -L$(CROSS_DIR)/m0p-q-Os -lspo --specs=nano.specs --specs=nosys.specs -nostartfiles \
	  -T$(EX_LD) -Wl,--gc-sections -Wl,-Map=$(@:.elf=.map) -o $@
