# firmware images: `make firmware BOARD=host|stm32f4 LAYOUT=hw_layouts/NAME.json` builds into
# build/firmware/BOARD-NAME/: lp_layout.h (generated from the layout by `latpanel layout export
# --format c`), then the protocol codec, the portable core and the board's port.
#   BOARD=stm32f4 (default): latpanel.elf (boot stub + application, what QEMU's -kernel and a
#     debugger flash), latpanel.bin (the application alone, for 0x08004000), boot-stub.bin (for
#     0x08000000), latpanel.map; prints flash and RAM use.
#   BOARD=host: the executable latpanel (the simulator's device).
#   Every board: latpanel.lpfw, the update image (protocol/FIRMWARE_IMAGE.md) of latpanel.bin
#     (stm32f4, load address 0x08004000) or of the host executable (load address 0), packed by
#     `python -m latpanel.flash.pack` with the layout id from `latpanel layout check --json` and the
#     version from LP_FIRMWARE_VERSION in firmware/src/lp_core.h; prints its size and CRC.
# Included by the top-level Makefile, which defines PY, LATPANEL, BUILD and setup.
BOARD ?= stm32f4
LAYOUT ?= hw_layouts/hex256.json

FW_BOARDS := host stm32f4
FW_NAME := $(basename $(notdir $(LAYOUT)))
FW_OUT := $(BUILD)/firmware/$(BOARD)-$(FW_NAME)
FW_HEADER := $(FW_OUT)/lp_layout.h
FW_COMMON_SRC := $(sort $(wildcard firmware/src/protocol/*.c firmware/src/core/*.c))
FW_PORT_SRC := $(sort $(wildcard firmware/ports/$(BOARD)/*.c))
FW_SRC := $(FW_COMMON_SRC) $(FW_PORT_SRC)
FW_OBJ := $(patsubst %.c,$(FW_OUT)/obj/%.o,$(FW_SRC))
FW_INC := -I$(FW_OUT) -Ifirmware/src -Ifirmware/src/protocol -Ifirmware/src/core -Ifirmware/ports/$(BOARD)
FW_WARN := -std=c11 -Wall -Wextra -Werror

ifeq ($(BOARD),stm32f4)
FW_CC := arm-none-eabi-gcc
FW_CFLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -ffunction-sections \
             -fdata-sections $(FW_WARN) $(STM32_CFLAGS)
FW_LDSCRIPT := firmware/ports/stm32f4/stm32f4.ld
FW_LDFLAGS := $(FW_CFLAGS) -nostartfiles --specs=nano.specs -Wl,--gc-sections -T$(FW_LDSCRIPT) \
              -Wl,-Map=$(FW_OUT)/latpanel.map
FW_IMAGE := $(FW_OUT)/latpanel.elf
FW_PAYLOAD := $(FW_OUT)/latpanel.bin
FW_LOAD_ADDRESS := 0x08004000
else
FW_CC := cc
FW_CFLAGS := -O2 -g $(FW_WARN)
FW_LDFLAGS := $(FW_CFLAGS)
FW_LDSCRIPT :=
FW_IMAGE := $(FW_OUT)/latpanel
FW_PAYLOAD := $(FW_IMAGE)
FW_LOAD_ADDRESS := 0
endif
FW_LPFW := $(FW_OUT)/latpanel.lpfw

.PHONY: firmware

# The inputs are checked, and lp_layout.h regenerated, before anything is built: one clear line
# for each way they can be wrong. The header is replaced only when it changed, so an unchanged
# layout rebuilds nothing.
firmware: setup
	@case " $(FW_BOARDS) " in *" $(BOARD) "*) ;; \
	  *) echo "make firmware: unknown BOARD '$(BOARD)' (one of: $(FW_BOARDS))" >&2; exit 1;; esac
	@test -f "$(LAYOUT)" || { echo "make firmware: layout file '$(LAYOUT)' not found" >&2; exit 1; }
	@test -n "$(FW_PORT_SRC)" || { echo "make firmware: no port sources in firmware/ports/$(BOARD)/" >&2; exit 1; }
	@mkdir -p $(FW_OUT)
	@if ! err=$$($(LATPANEL) layout export "$(LAYOUT)" --format c -o $(FW_HEADER).tmp 2>&1 >/dev/null); then \
	  rm -f $(FW_HEADER).tmp; rmdir $(FW_OUT) 2>/dev/null; \
	  echo "make firmware: $(LAYOUT) is not a valid layout: $$(echo "$$err" | head -n 1 | sed 's/^latpanel: error: //')" >&2; \
	  exit 1; \
	fi
	@if cmp -s $(FW_HEADER).tmp $(FW_HEADER); then rm -f $(FW_HEADER).tmp; \
	else mv $(FW_HEADER).tmp $(FW_HEADER); echo "  GEN  $(FW_HEADER)"; fi
	@$(MAKE) --no-print-directory fw-image BOARD=$(BOARD) LAYOUT=$(LAYOUT)

$(FW_HEADER):
	@echo "make firmware: $@ is missing; build with make firmware BOARD=$(BOARD) LAYOUT=$(LAYOUT)" >&2; exit 1

$(FW_OUT)/obj/%.o: %.c $(FW_HEADER) firmware/firmware.mk
	@mkdir -p $(@D)
	@echo "  CC   $<"
	@$(FW_CC) $(FW_CFLAGS) $(FW_INC) -MMD -MP -c $< -o $@

-include $(FW_OBJ:.o=.d)

.PHONY: fw-image fw-lpfw

# The update image, repacked on every build (it takes well under a second): its inputs are the
# payload, the layout id and lp_core.h, and re-reading them is simpler than listing them as
# prerequisites correctly.
fw-lpfw: $(FW_IMAGE)
	@lid=$$($(LATPANEL) layout check "$(LAYOUT)" --json | $(PY) -c 'import json, sys; print(json.load(sys.stdin)["layout_id"])') \
	  && test -n "$$lid" || { echo "make firmware: no layout id for $(LAYOUT)" >&2; exit 1; }; \
	$(PY) -m latpanel.flash.pack --board $(BOARD) --layout-id $$lid --version-from firmware/src/lp_core.h \
	  --load-address $(FW_LOAD_ADDRESS) $(FW_PAYLOAD) -o $(FW_LPFW)

ifeq ($(BOARD),stm32f4)
fw-image: $(FW_IMAGE) fw-lpfw
	@arm-none-eabi-size $(FW_IMAGE)
	@arm-none-eabi-size -A $(FW_IMAGE) | awk ' \
	  $$1 == ".boot_stub" { stub = $$2 } \
	  $$1 == ".text" || $$1 == ".ARM.exidx" { app += $$2 } \
	  $$1 == ".data" { app += $$2; ram += $$2 } \
	  $$1 == ".bss" { ram += $$2 } \
	  $$1 == ".stack" { stack = $$2; ram += $$2 } \
	  END { printf "flash %d B of 1024 KB, RAM %d B of 128 KB (application %d B of its 48 KB at 0x08004000, boot stub %d B; RAM includes %d B stack)\n", \
	        stub + app, ram, app, stub, stack }'
	@echo "firmware: $(FW_OUT)/latpanel.elf, latpanel.bin (at 0x08004000), boot-stub.bin (at 0x08000000), latpanel.lpfw"

$(FW_IMAGE): $(FW_OBJ) $(FW_LDSCRIPT)
	@echo "  LD   $@"
	@$(FW_CC) $(FW_LDFLAGS) $(FW_OBJ) -o $@
	@arm-none-eabi-objcopy -O binary -j .text -j .ARM.exidx -j .data $@ $(FW_OUT)/latpanel.bin
	@arm-none-eabi-objcopy -O binary -j .boot_stub $@ $(FW_OUT)/boot-stub.bin
else
fw-image: $(FW_IMAGE) fw-lpfw
	@echo "firmware: $(FW_IMAGE), $(FW_LPFW)"

$(FW_IMAGE): $(FW_OBJ)
	@echo "  LD   $@"
	@$(FW_CC) $(FW_LDFLAGS) $(FW_OBJ) -o $@
endif

