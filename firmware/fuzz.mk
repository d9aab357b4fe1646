# libFuzzer target (included by firmware/Makefile; not part of `make test`):
#   make -C firmware fuzz                 build, then fuzz each build FUZZ_SECONDS
#   make -C firmware fuzz-build           build only
#   make -C firmware fuzz FUZZ_SECONDS=600
# Needs clang with libFuzzer (Debian: clang, which brings libclang-rt-dev).
# Corpora persist under build/firmware/fuzz/corpus-*; crashing inputs land in
# build/firmware/fuzz/artifacts-*/ (each becomes a regression test in
# tests/firmware/test_fuzz_regress.c).
CLANG        ?= clang
FUZZ_SECONDS ?= 120
FUZZ_DIR     := $(BUILD)/firmware/fuzz
FUZZ_BUILDS  := f32 q
FUZZ_SRC     := $(SPO_DIR)/fuzz/fuzz_spo.c $(ROOT)/tests/firmware/exact_ref.c
FUZZ_FLAGS   := -std=c99 -DSPO_USE_C11_ATOMICS=0 -g -O1 -fno-omit-frame-pointer \
                -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
                -Wall -Wextra -Wpedantic -Wconversion -Wshadow -Werror

.PHONY: fuzz fuzz-build
fuzz-build: $(foreach b,$(FUZZ_BUILDS),$(FUZZ_DIR)/fuzz-$(b))

$(FUZZ_DIR)/fuzz-%: $(FUZZ_SRC) $(ROOT)/tests/firmware/exact_ref.h $(SPO_SRCS) $(SPO_HDRS)
	@command -v $(CLANG) >/dev/null || { echo "fuzz: $(CLANG) not found (apt-get install clang)" >&2; exit 2; }
	@mkdir -p $(@D)
	$(CLANG) $(FUZZ_FLAGS) $(if $(filter q,$*),-DSPO_FIXED=1,) -I$(SPO_INC) -I$(ROOT)/tests/firmware \
	  $(FUZZ_SRC) $(SPO_SRCS) -lm -o $@

fuzz: fuzz-build
	@for b in $(FUZZ_BUILDS); do \
	  mkdir -p $(FUZZ_DIR)/corpus-$$b $(FUZZ_DIR)/artifacts-$$b; \
	  echo "== fuzz-$$b for $(FUZZ_SECONDS) s"; \
	  $(FUZZ_DIR)/fuzz-$$b -max_total_time=$(FUZZ_SECONDS) -max_len=4096 -timeout=10 \
	    -print_final_stats=1 -artifact_prefix=$(FUZZ_DIR)/artifacts-$$b/ \
	    $(FUZZ_DIR)/corpus-$$b 2>&1 | grep -E 'DONE|INITED|stat::|ERROR|SUMMARY|artifact|Test unit written' ; \
	  st=$${PIPESTATUS[0]}; [ $$st -eq 0 ] || { echo "fuzz-$$b: failure (exit $$st)" >&2; exit 1; }; \
	done
