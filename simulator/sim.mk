# The simulator engine: `make sim-lib LAYOUT=hw_layouts/NAME.json` builds build/sim/NAME/liblpsim.so,
# the real firmware core (protocol codec, core, bootloader, the host port with its boot ROM) built
# for that layout, with the simulator's engine and virtual board (simulator/*.c), as one shared
# library that host/latpanel/sim/engine.py loads through ctypes. lp_layout.h is generated from the
# layout as for `make firmware` (and replaced only when it changed, so an unchanged layout
# rebuilds nothing).
# Included by the top-level Makefile, which defines PY, LATPANEL, BUILD and setup.
SIM_LAYOUT := $(if $(LAYOUT),$(LAYOUT),hw_layouts/hex256.json)
SIM_NAME := $(basename $(notdir $(SIM_LAYOUT)))
SIM_OUT := $(BUILD)/sim/$(SIM_NAME)
SIM_HEADER := $(SIM_OUT)/lp_layout.h
SIM_LIB := $(SIM_OUT)/liblpsim.so
SIM_SRC := $(sort $(wildcard firmware/src/protocol/*.c firmware/src/core/*.c firmware/src/boot/*.c \
                             firmware/ports/host/lp_port_host_*.c firmware/ports/host/lp_host_boot.c simulator/*.c))
SIM_OBJ := $(patsubst %.c,$(SIM_OUT)/obj/%.o,$(SIM_SRC))
SIM_INC := -I$(SIM_OUT) -Ifirmware/src -Ifirmware/src/protocol -Ifirmware/src/core -Ifirmware/src/boot \
           -Ifirmware/ports/host -Isimulator
SIM_CFLAGS := -fPIC -O2 -std=c11 -Wall -Wextra -Werror

.PHONY: sim-lib sim-so

sim-lib: setup
	@test -f "$(SIM_LAYOUT)" || { echo "make sim-lib: layout file '$(SIM_LAYOUT)' not found" >&2; exit 1; }
	@mkdir -p $(SIM_OUT)
	@if ! err=$$($(LATPANEL) layout export "$(SIM_LAYOUT)" --format c -o $(SIM_HEADER:.h=.new.h) 2>&1 >/dev/null); then \
	  rm -f $(SIM_HEADER:.h=.new.h); rmdir $(SIM_OUT) 2>/dev/null; \
	  echo "make sim-lib: $(SIM_LAYOUT) is not a valid layout: $$(echo "$$err" | head -n 1 | sed 's/^latpanel: error: //')" >&2; \
	  exit 1; \
	fi
	@if cmp -s $(SIM_HEADER:.h=.new.h) $(SIM_HEADER); then rm -f $(SIM_HEADER:.h=.new.h); \
	else mv $(SIM_HEADER:.h=.new.h) $(SIM_HEADER); echo "  GEN  $(SIM_HEADER)"; fi
	@$(MAKE) --no-print-directory sim-so LAYOUT=$(SIM_LAYOUT)

sim-so: $(SIM_LIB)
	@touch $(SIM_LIB) # a rebuild that changed nothing still marks the library as checked
	@echo "sim: $(SIM_LIB)"

$(SIM_LIB): $(SIM_OBJ)
	@echo "  LD   $@"
	@cc -shared $(SIM_CFLAGS) $(SIM_OBJ) -o $@.tmp && mv $@.tmp $@

$(SIM_OUT)/obj/%.o: %.c $(SIM_HEADER) simulator/sim.mk
	@mkdir -p $(@D)
	@echo "  CC   $<"
	@cc $(SIM_CFLAGS) $(SIM_INC) -MMD -MP -c $< -o $@

-include $(SIM_OBJ:.o=.d)
