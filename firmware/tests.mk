# firmware C codec: `make ctest` (unit and vector tests under ctest) and `make fuzz` (libFuzzer,
# about 60 s). Included by the top-level Makefile, which defines PY, BUILD and setup.
FW_TESTS_BUILD := $(BUILD)/firmware-tests
FW_FUZZ_BUILD := $(BUILD)/fuzz
FUZZ_TIME ?= 60
FW_CMAKE_PY := -DPython3_EXECUTABLE=$(CURDIR)/$(PY)

.PHONY: ctest fuzz

ctest: setup
	@cmake -S firmware -B $(FW_TESTS_BUILD) $(FW_CMAKE_PY) --log-level=WARNING
	@cmake --build $(FW_TESTS_BUILD) --parallel -- --no-print-directory
	ctest --test-dir $(FW_TESTS_BUILD) --output-on-failure

# Fails on any finding (crash, sanitizer report, leak, timeout); the log is in build/fuzz/fuzz.log,
# a failing input in build/fuzz/artifacts/. New corpus entries accumulate in build/fuzz/corpus.
fuzz: setup
	@cmake -S firmware -B $(FW_FUZZ_BUILD) -DCMAKE_C_COMPILER=clang -DLP_FUZZ=ON $(FW_CMAKE_PY) --log-level=WARNING
	@cmake --build $(FW_FUZZ_BUILD) --parallel --target fuzz_decoder fuzz_seeds -- --no-print-directory
	@mkdir -p $(FW_FUZZ_BUILD)/corpus $(FW_FUZZ_BUILD)/artifacts
	@echo "fuzzing the decoder for $(FUZZ_TIME) s (log: $(FW_FUZZ_BUILD)/fuzz.log)"
	@$(FW_FUZZ_BUILD)/fuzz_decoder -max_total_time=$(FUZZ_TIME) -max_len=8192 -timeout=10 \
	    -print_final_stats=1 -artifact_prefix=$(FW_FUZZ_BUILD)/artifacts/ \
	    $(FW_FUZZ_BUILD)/corpus $(FW_FUZZ_BUILD)/seeds >$(FW_FUZZ_BUILD)/fuzz.log 2>&1; \
	status=$$?; \
	runs=$$(sed -n 's/^stat::number_of_executed_units: *//p' $(FW_FUZZ_BUILD)/fuzz.log); \
	if [ $$status -ne 0 ]; then \
	  tail -n 60 $(FW_FUZZ_BUILD)/fuzz.log; \
	  echo "fuzz: FAILED after $${runs:-?} executions (exit $$status); input in $(FW_FUZZ_BUILD)/artifacts/" >&2; \
	  exit 1; \
	fi; \
	echo "fuzz: $$runs executions, no findings"
