# Fuzzing the observer node's datagram decoding (included by harness/Makefile):
#   make -C harness fuzz-replay   the target through a plain driver under
#                                 ASan+UBSan (g++), over tests/harness/corpus/fuzz
#                                 and seeded mutations of it; part of make test
#   make -C harness fuzz          coverage-guided libFuzzer runs (clang; `make fuzz`
#                                 at the top level installs it), FUZZ_SECONDS each
#                                 (default 120)
# Variants: the paper design (float and fixed point) and the multinode design
# (float). Crashing inputs land in build/harness/fuzz/artifacts-<variant>/;
# add each to tests/harness/corpus/fuzz/ (generate.py --fuzz-seed) to keep it
# replayed.
FUZZ_DIR      := $(HB)/fuzz
FUZZ_SEEDS    := $(ROOT)/tests/harness/corpus/fuzz
FUZZ_SECONDS  ?= 120
FUZZ_VARIANTS := paper-f32 paper-q multinode-f32
FUZZ_DESIGNS  := $(sort $(foreach v,$(FUZZ_VARIANTS),$(word 1,$(subst -, ,$(v)))))
CLANGXX       ?= clang++
CLANG         ?= clang
SAN           := $(DEBUG) -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all
# The replay build (in make test) at -O0: it compiles four times faster and
# runs only a few thousand inputs; libFuzzer at -O1.
SAN_replay    := -O0 $(SAN) -DEIGEN_MALLOC_ALREADY_ALIGNED=1
SAN_libfuzzer := -O1 $(SAN)
FUZZ_CXXFLAGS := -std=c++17 -Wall -Wextra -Wpedantic -Wshadow -Werror

.PHONY: fuzz fuzz-build fuzz-replay

# $(1) tool (replay: g++, libfuzzer: clang), $(2) C++ compiler, $(3) C
# compiler, $(4) extra flags for the harness objects, $(5) link flags
define fuzztool
$(FUZZ_DIR)/$(1)/common/%.o: $(HARNESS_DIR)/src/%.cpp | $(STAMP)
	@mkdir -p $$(@D)
	$(Q)$(2) $(CPPFLAGS) $(FUZZ_CXXFLAGS) $(DEPFLAGS) $(SAN_$(1)) $(4) -c $$< -o $$@
endef

# The objects that depend on the tool only, and on the tool and the design:
# $(1) tool, $(2) C++ compiler, $(3) flags of the target object, $(4) flags
# of the harness objects; $(5) design.
define fuzztarget
$(FUZZ_DIR)/$(1)/fuzz_datagram.o: $(HARNESS_DIR)/src/fuzz/fuzz_datagram.cpp | $(STAMP)
	@mkdir -p $$(@D)
	$(Q)$(2) $(CPPFLAGS) $(FUZZ_CXXFLAGS) $(DEPFLAGS) $(SAN_$(1)) $(3) -c $$< -o $$@
endef
define fuzzdesign
$(FUZZ_DIR)/$(1)/$(5)/design_model.o: $(HARNESS_DIR)/src/design_model.cpp $(DESIGN_ROOT)/$(5)/harness/spo_model.h | $(STAMP)
	@mkdir -p $$(@D)
	$(Q)$(2) $(CPPFLAGS) $(FUZZ_CXXFLAGS) $(DEPFLAGS) $(SAN_$(1)) $(4) -I$(DESIGN_ROOT)/$(5)/harness \
	  -DSPO_HARNESS_DESIGN_JSON='"$(DESIGN_ROOT)/$(5)/design.json"' -c $$< -o $$@
endef

# $(1) tool, $(2) design, $(3) build, $(4) -DSPO_FIXED=1 or empty, $(5) C++,
# $(6) C compiler, $(7) unused (the target object is fuzztarget's), $(8) link
# flags, $(9) driver object, $(10) flags of the harness objects
define fuzzvariant
$(FUZZ_DIR)/$(1)/$(2)-$(3)/fw_%.o: $(HARNESS_DIR)/src/fw_%.cpp $(DESIGN_ROOT)/$(2)/firmware/spo_design.h | $(STAMP)
	@mkdir -p $$(@D)
	$(Q)$(5) $(CPPFLAGS) $(FUZZ_CXXFLAGS) $(DEPFLAGS) $(SAN_$(1)) $(4) $(10) -I$(SPO_INC) -I$(DESIGN_ROOT)/$(2)/firmware -c $$< -o $$@
$(FUZZ_DIR)/$(1)/$(2)-$(3)/spo_design.o: $(DESIGN_ROOT)/$(2)/firmware/spo_design.c
	@mkdir -p $$(@D)
	$(Q)$(6) $(SPO_STD) $(DEPFLAGS) $(SAN_$(1)) $(10) -Wall -Wextra -Werror $(4) -I$(SPO_INC) -I$(DESIGN_ROOT)/$(2)/firmware -c $$< -o $$@
$(FUZZ_DIR)/$(1)/$(2)-$(3)/spo.o: $(SPO_SRCS)
	@mkdir -p $$(@D)
	$(Q)$(6) $(SPO_STD) $(DEPFLAGS) $(SAN_$(1)) $(10) $(SPO_WARN) $(4) -I$(SPO_INC) -c $$< -o $$@
$(FUZZ_DIR)/$(1)/fuzz-$(2)-$(3): $(FUZZ_COMMON_$(1)) \
    $(addprefix $(FUZZ_DIR)/$(1)/$(2)-$(3)/,$(addsuffix .o,$(FW_SRCS)) spo_design.o spo.o) \
    $(FUZZ_DIR)/$(1)/$(2)/design_model.o $(FUZZ_DIR)/$(1)/fuzz_datagram.o $(9) \
    $(FUZZ_LINKED_$(1))
	$(Q)$(5) $(SAN_$(1)) $(8) $$^ $(LDLIBS) -o $$@
endef

# The objects every fuzz binary links besides its design's: every harness
# source but the command line and the commands (the fuzz target has its own
# main and calls none of them). libFuzzer builds instrument all of them.
# The replay build (in make test) instruments the datagram path (the
# observer role, the LCM decoding, the firmware binding and library, the
# design loader) and links the rest (plant and monitor roles, plant
# simulation, scenario, records, network) from the harness's own build,
# which they never reach from the fuzz target: ASan and UBSan check what is
# instrumented, and the harness sources compile once instead of twice. Those
# objects (FUZZ_LINKED) come last on the link line, so that of an inline
# function both carry the linker keeps the instrumented copy. Inline code
# must also agree on Eigen's allocation, which by default differs under ASan
# (aligned by hand) from the plain build (malloc's own 16-byte alignment): a
# matrix allocated by one and freed by the other corrupts the heap. The
# replay build therefore sets EIGEN_MALLOC_ALREADY_ALIGNED=1 as the plain
# build has it (ASan's malloc on x86-64 aligns to 16 bytes as glibc's does).
FUZZ_SRCS               := $(filter-out main cli cmd_%,$(COMMON_SRCS))
FUZZ_SANITIZED_replay   := $(filter-out main cli cmd_%,$(CMD_SRCS))
FUZZ_COMMON_replay      := $(addprefix $(FUZZ_DIR)/replay/common/,$(addsuffix .o,$(FUZZ_SANITIZED_replay)))
FUZZ_LINKED_replay      := $(SIM_OBJS)
FUZZ_COMMON_libfuzzer   := $(addprefix $(FUZZ_DIR)/libfuzzer/common/,$(addsuffix .o,$(FUZZ_SRCS)))
FUZZ_LINKED_libfuzzer   :=

# The plain driver (in make test).
$(FUZZ_DIR)/replay/replay_main.o: $(HARNESS_DIR)/src/fuzz/replay_main.cpp
	@mkdir -p $(@D)
	$(Q)$(CXX) $(FUZZ_CXXFLAGS) $(DEPFLAGS) $(SAN_replay) -c $< -o $@
$(eval $(call fuzztool,replay,$(CXX),$(CC),))
$(eval $(call fuzztarget,replay,$(CXX),))
$(foreach d,$(FUZZ_DESIGNS),$(eval $(call fuzzdesign,replay,$(CXX),,,$(d))))
$(foreach v,$(FUZZ_VARIANTS),$(eval $(call fuzzvariant,replay,$(word 1,$(subst -, ,$(v))),$(word 2,$(subst -, ,$(v))),$(if $(findstring -q,$(v)),-DSPO_FIXED=1,),$(CXX),$(CC),,,$(FUZZ_DIR)/replay/replay_main.o,)))

-include $(wildcard $(FUZZ_DIR)/*/*.d $(FUZZ_DIR)/*/*/*.d)

fuzz-replay: $(foreach v,$(FUZZ_VARIANTS),$(FUZZ_DIR)/replay/fuzz-$(v))
	@for v in $(FUZZ_VARIANTS); do echo "fuzz-replay $$v"; $(FUZZ_DIR)/replay/fuzz-$$v $(FUZZ_SEEDS); done

# libFuzzer (clang): the target object with -fsanitize=fuzzer, the rest
# instrumented for coverage without libFuzzer's main.
$(eval $(call fuzztool,libfuzzer,$(CLANGXX),$(CLANG),-fsanitize=fuzzer-no-link))
$(eval $(call fuzztarget,libfuzzer,$(CLANGXX),-fsanitize=fuzzer))
$(foreach d,$(FUZZ_DESIGNS),$(eval $(call fuzzdesign,libfuzzer,$(CLANGXX),,-fsanitize=fuzzer-no-link,$(d))))
$(foreach v,$(FUZZ_VARIANTS),$(eval $(call fuzzvariant,libfuzzer,$(word 1,$(subst -, ,$(v))),$(word 2,$(subst -, ,$(v))),$(if $(findstring -q,$(v)),-DSPO_FIXED=1,),$(CLANGXX),$(CLANG),-fsanitize=fuzzer,-fsanitize=fuzzer,,-fsanitize=fuzzer-no-link)))

fuzz-build:
	@command -v $(CLANGXX) >/dev/null || { echo "harness fuzz: $(CLANGXX) not found; \`make fuzz\` at the top level installs it" >&2; exit 2; }
	$(MAKE) $(foreach v,$(FUZZ_VARIANTS),$(FUZZ_DIR)/libfuzzer/fuzz-$(v))

fuzz: fuzz-build
	@for v in $(FUZZ_VARIANTS); do \
	  mkdir -p $(FUZZ_DIR)/corpus-$$v $(FUZZ_DIR)/artifacts-$$v; \
	  echo "== harness fuzz-$$v for $(FUZZ_SECONDS) s"; \
	  $(FUZZ_DIR)/libfuzzer/fuzz-$$v -max_total_time=$(FUZZ_SECONDS) -max_len=8192 -timeout=20 \
	    -print_final_stats=1 -artifact_prefix=$(FUZZ_DIR)/artifacts-$$v/ \
	    $(FUZZ_DIR)/corpus-$$v $(FUZZ_SEEDS) 2>&1 | grep -E 'DONE|INITED|stat::|ERROR|SUMMARY|artifact|Test unit written' ; \
	  st=$${PIPESTATUS[0]}; [ $$st -eq 0 ] || { echo "harness fuzz-$$v: failure (exit $$st)" >&2; exit 1; }; \
	done
