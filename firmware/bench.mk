# Benchmarks (included by firmware/Makefile): `make -C firmware bench`.
BENCH_DIR    := $(BUILD)/firmware/bench
BENCH_BUILDS := m4f-f32 m4-q m0p-q
CPU_M4       := -mcpu=cortex-m4 -mthumb
bench_cpu     = $(if $(findstring m4f,$(1)),$(CPU_M4F),$(if $(findstring m4-,$(1)),$(CPU_M4),$(CPU_M0P)))
bench_num     = $(if $(findstring -q,$(1)),-DSPO_FIXED=1,)
BENCH_CFG_DIR := $(BENCH_DIR)/configs
BENCH_CFGS   := spo_bench_paper_euler spo_bench_paper_exact spo_bench_n10_euler spo_bench_n10_exact
BENCH_CFG_C  := $(foreach c,$(BENCH_CFGS),$(BENCH_CFG_DIR)/$(c).c)
BENCH_SRCS   := $(SPO_SRCS) $(SPO_DIR)/bench/bench_main.c $(BENCH_CFG_C)
BENCH_GEN    := $(SPO_DIR)/tools/gen_bench_config.py $(ROOT)/host_design/outputs/codegen.py \
                $(ROOT)/host_design/examples/paper.toml

.PHONY: bench bench-flows bench-long
bench: $(foreach b,$(BENCH_BUILDS),$(BENCH_DIR)/bench-$(b).elf) cross-objs bench-flows bench-long
	@$(PY) $(SPO_DIR)/tools/bench_unicorn.py $(foreach b,$(BENCH_BUILDS),$(b)=$(BENCH_DIR)/bench-$(b).elf)
	@echo "Flash of the library code (text of spo.o, arm-none-eabi-size):"
	@for c in $(CROSS_CFGS); do printf '  %-12s %6s bytes\n' $$c "$$($(ARM_SIZE) $(CROSS_DIR)/$$c/spo.o | awk 'NR==2{print $$1}')"; done

# Accuracy and cost of both flows against epsilon; table, flows.json, flows.png.
bench-flows: $(BENCH_DIR)/bench-m4f-f32.elf $(BENCH_DIR)/bench-m0p-q.elf
	@$(PY) $(SPO_DIR)/tools/bench_flows.py $(BENCH_DIR) $^

# The 2 h paper run across the timer wrap, both flows and backends (test_paper_run -DLONG_RUN).
bench-long:
	@$(MAKE) --no-print-directory -C $(ROOT)/tests/firmware long 2>&1 | grep -E 'paper run|FAIL|Error'


$(BENCH_CFG_DIR)/.stamp: $(BENCH_GEN)
	@mkdir -p $(@D)
	$(Q)$(PY) $(SPO_DIR)/tools/gen_bench_config.py $(@D)
	@touch $@
$(BENCH_CFG_C): $(BENCH_CFG_DIR)/.stamp

BENCH_LDFLAGS := --specs=nano.specs --specs=nosys.specs -nostartfiles -T$(EX_LD) -Wl,--gc-sections \
  $(foreach f,init receive advance values word,-Wl,--undefined=bench_$(f))

# $(1) build, $(2) image suffix, $(3) extra flags
define bench_rules
$(BENCH_DIR)/bench-$(1)$(2).elf: $(BENCH_SRCS) $(SPO_HDRS) $(EX_LD)
	@mkdir -p $$(@D)
	$(Q)$(ARM_CC) $(call bench_cpu,$(1)) -O2 $(call bench_num,$(1)) $(3) $(ARM_COMMON) -I$(SPO_INC) \
	  -I$(BENCH_CFG_DIR) $(BENCH_SRCS) $(BENCH_LDFLAGS) -o $$@
endef
$(foreach b,$(BENCH_BUILDS),$(eval $(call bench_rules,$(b),,)))
$(foreach b,$(BENCH_BUILDS),$(eval $(call bench_rules,$(b),-noasm,-DSPO_NO_ASM)))

# The assembly inner loops (spo_arith_q.h, spo_arith_f32.h) against the C loops, bit for bit, in
# unicorn: part of `make cross` and so of `make test`.
.PHONY: cross-check-asm
cross-check-asm: $(foreach b,m4f-f32 m0p-q,$(BENCH_DIR)/bench-$(b).elf $(BENCH_DIR)/bench-$(b)-noasm.elf)
	@$(PY) $(SPO_DIR)/tools/check_asm.py $^
