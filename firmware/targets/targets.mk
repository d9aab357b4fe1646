# Processor-in-the-loop images on QEMU (included by firmware/Makefile;
# docs/firmware.md, "On a Cortex-M (QEMU)").
#   make -C firmware pil-images   the two images, their sizes and stack figures
#   make -C firmware pil-check    boot each in qemu-system-arm, drive it with the
#                                 paper design's packets, replay its call log on a
#                                 host build of the library (tests/firmware/test_pil.py)
# The images link the library objects of the cross builds unchanged
# ($(CROSS_DIR)/m4f-f32-Os/spo.o, m0p-q-Os/spo.o); only the application, the
# startup code and the design's configuration are compiled here, with the same
# CPU, optimisation and numeric flags as those objects.
TGT_DIR      := $(SPO_DIR)/targets
PIL_DIR      := $(BUILD)/firmware/pil
PIL_DESIGN   ?= $(BUILD)/design/paper
PIL_CFG_DIR  := $(PIL_DESIGN)/firmware
PIL_CFG_C    := $(PIL_CFG_DIR)/spo_design.c
PIL_IMAGES   := an386-f32 an385-q
TGT_SRCS     := $(addprefix $(TGT_DIR)/,tgt_main.c tgt_startup.c tgt_frame.c)
TGT_HDRS     := $(addprefix $(TGT_DIR)/,tgt_mps2.h tgt_proto.h tgt_startup.h)
PIL_TEST_DIR := $(ROOT)/tests/firmware
QEMU         ?= qemu-system-arm
ARM_READELF  := $(ARM_PREFIX)readelf

# image -> its library build (cross.mk) and machine
pil_cfg      = $(if $(findstring f32,$(1)),m4f-f32-Os,m0p-q-Os)
pil_machine  = mps2-$(firstword $(subst -, ,$(1)))
# The architecture the linker recorded for the whole image (it merges every
# object's attributes): v6S-M proves the M0+ image holds no ARMv7-M code,
# which the Cortex-M3 of mps2-an385 would execute without complaint.
pil_arch     = $(if $(findstring f32,$(1)),v7E-M,v6S-M)

.PHONY: pil-images pil-host pil-check
pil-images: $(foreach i,$(PIL_IMAGES),$(PIL_DIR)/$(i)/stack.json)
	@$(PY) $(SPO_DIR)/tools/pil_stack.py --table $(foreach i,$(PIL_IMAGES),$(PIL_DIR)/$(i)/stack.json)

$(PIL_CFG_C):
	@echo "pil: $@ is missing; run 'make designs' at the top level first" >&2; exit 1

# $(1) image; application objects with -fstack-usage, which does not change the
# generated code.
define pil_rules
$(PIL_DIR)/$(1)/obj/%.o: $(TGT_DIR)/%.c $(TGT_HDRS) $(SPO_INC)/spo/spo.h $(SPO_INC)/spo/spo_scalar.h $(PIL_CFG_C)
	@mkdir -p $$(@D)
	$(Q)$(ARM_CC) $(call cross_cpu,$(call pil_cfg,$(1))) -Os $(call cross_num,$(call pil_cfg,$(1))) \
	  $(ARM_COMMON) -I$(SPO_INC) -I$(PIL_CFG_DIR) -fstack-usage -c $$< -o $$@

$(PIL_DIR)/$(1)/obj/spo_design.o: $(PIL_CFG_C) $(SPO_INC)/spo/spo.h $(SPO_INC)/spo/spo_scalar.h
	@mkdir -p $$(@D)
	$(Q)$(ARM_CC) $(call cross_cpu,$(call pil_cfg,$(1))) -Os $(call cross_num,$(call pil_cfg,$(1))) \
	  $(ARM_COMMON) -I$(SPO_INC) -I$(PIL_CFG_DIR) -fstack-usage -c $$< -o $$@

# The library's frames: the cross build's command with -fstack-usage added,
# kept only if its code is the linked object's, instruction for instruction.
$(PIL_DIR)/$(1)/su/spo.o: $(SPO_SRCS) $(SPO_HDRS) $(CROSS_DIR)/$(call pil_cfg,$(1))/spo.o
	@mkdir -p $$(@D)
	$(Q)$(ARM_CC) $(call cross_cpu,$(call pil_cfg,$(1))) -Os $(call cross_num,$(call pil_cfg,$(1))) \
	  $(ARM_COMMON) -I$(SPO_INC) -fstack-usage -c $(SPO_SRCS) -o $$@
	$(Q)cmp -s <($(ARM_OBJDUMP) -d $$@ | tail -n +3) \
	  <($(ARM_OBJDUMP) -d $(CROSS_DIR)/$(call pil_cfg,$(1))/spo.o | tail -n +3) || \
	  { echo "pil: $$@ differs from the cross object; its stack figures would not apply" >&2; exit 1; }

$(PIL_DIR)/$(1)/pil.elf: $(foreach s,tgt_main tgt_startup tgt_frame spo_design,$(PIL_DIR)/$(1)/obj/$(s).o) \
    $(CROSS_DIR)/$(call pil_cfg,$(1))/spo.o $(TGT_DIR)/mps2_$(firstword $(subst -, ,$(1))).ld $(TGT_DIR)/mps2_sections.ld
	$(Q)$(ARM_CC) $(call cross_cpu,$(call pil_cfg,$(1))) -Os $$(filter %.o,$$^) --specs=nano.specs \
	  -nostartfiles -L$(TGT_DIR) -T$(TGT_DIR)/mps2_$(firstword $(subst -, ,$(1))).ld -Wl,--gc-sections \
	  -Wl,-Map=$$(@:.elf=.map) -o $$@
	$(Q)$(ARM_READELF) -A $$@ | grep -q "Tag_CPU_arch: $(call pil_arch,$(1))$$$$" || \
	  { echo "pil: $$@ is not $(call pil_arch,$(1)) code" >&2; rm -f $$@; exit 1; }

$(PIL_DIR)/$(1)/stack.json: $(PIL_DIR)/$(1)/pil.elf $(PIL_DIR)/$(1)/su/spo.o $(SPO_DIR)/tools/pil_stack.py
	$(Q)$(PY) $(SPO_DIR)/tools/pil_stack.py --elf $$< --objdump $(ARM_OBJDUMP) --size $(ARM_SIZE) \
	  --machine $(call pil_machine,$(1)) --su $(PIL_DIR)/$(1)/obj $(PIL_DIR)/$(1)/su --out $$@
endef
$(foreach i,$(PIL_IMAGES),$(eval $(call pil_rules,$(i))))

# Host builds of the same library for the replay: the same SPO_FIXED, and in
# float32 a fused multiply-add exactly where the M4F fuses (SPO_FORCE_FMAF,
# src/spo_arith_f32.h; -ffp-contract=off so that the compiler fuses nothing else).
PIL_HOST_SRCS := $(SPO_SRCS) $(PIL_CFG_C) $(PIL_TEST_DIR)/pil_host.c
PIL_HOST_FLAGS := $(SPO_STD) $(SPO_WARN) -O2 -fPIC -shared -ffp-contract=off -I$(SPO_INC) -I$(PIL_CFG_DIR)

pil-host: $(PIL_DIR)/host/libpil_f32.so $(PIL_DIR)/host/libpil_q.so $(PIL_DIR)/host/libpil_f32_nofma.so

$(PIL_DIR)/host/libpil_f32.so: $(PIL_HOST_SRCS) $(SPO_HDRS)
	@mkdir -p $(@D)
	$(Q)$(CC) $(PIL_HOST_FLAGS) -DSPO_FORCE_FMAF=1 $(PIL_HOST_SRCS) -o $@ -lm

# The float build without SPO_FORCE_FMAF: the test requires its replay to differ,
# so that a bit-exact result cannot come from a replay that compares nothing.
$(PIL_DIR)/host/libpil_f32_nofma.so: $(PIL_HOST_SRCS) $(SPO_HDRS)
	@mkdir -p $(@D)
	$(Q)$(CC) $(PIL_HOST_FLAGS) $(PIL_HOST_SRCS) -o $@

$(PIL_DIR)/host/libpil_q.so: $(PIL_HOST_SRCS) $(SPO_HDRS)
	@mkdir -p $(@D)
	$(Q)$(CC) $(PIL_HOST_FLAGS) -DSPO_FIXED=1 $(PIL_HOST_SRCS) -o $@

pil-check: pil-images pil-host
	@command -v $(QEMU) >/dev/null || { echo "pil: $(QEMU) not found (make deps-apt)" >&2; exit 1; }
	@PIL_DIR=$(PIL_DIR) PIL_DESIGN=$(PIL_DESIGN) QEMU=$(QEMU) $(PY) -m pytest -q -p no:cacheprovider \
	  -n 2 --dist loadgroup --durations=5 $(PIL_TEST_DIR)/test_pil.py
