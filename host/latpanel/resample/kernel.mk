# The resampling kernel: `make resample-lib` builds build/native/libresample.so from
# host/latpanel/resample/kernel.c (applying the operator to a frame) and coverage.c (building the
# operator), which host/latpanel/resample/native.py loads through ctypes (and builds this way on
# demand when it is missing or older than its sources). Needs only a C compiler.
# Included by the top-level Makefile, which defines BUILD.
RESAMPLE_SRC := host/latpanel/resample/kernel.c host/latpanel/resample/coverage.c
RESAMPLE_LIB := $(BUILD)/native/libresample.so
RESAMPLE_CFLAGS := -fPIC -O2 -std=c11 -Wall -Wextra -Werror

.PHONY: resample-lib

resample-lib: $(RESAMPLE_LIB)
	@echo "resample: $(RESAMPLE_LIB)"

$(RESAMPLE_LIB): $(RESAMPLE_SRC) host/latpanel/resample/kernel.mk
	@mkdir -p $(@D)
	@echo "  CC   $@"
	@cc -shared $(RESAMPLE_CFLAGS) $(RESAMPLE_SRC) -lm -o $@.tmp.$$$$ && mv -f $@.tmp.$$$$ $@
