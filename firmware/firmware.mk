# firmware images: `make firmware BOARD=host|stm32f4 LAYOUT=hw_layouts/NAME.json` builds into
# build/firmware/BOARD-NAME/: lp_layout.h (generated from the layout by `latpanel layout export
# --format c`), then the protocol codec, the portable core, the boot core (firmware/src/boot) and
# the board's port.
#   BOARD=stm32f4 (default): two programs (firmware/ports/stm32f4/README.md).
#     The memory map is firmware/ports/stm32f4/stm32f4_memory.ld's (the addresses and sizes below
#     are read from it: FW_MAP):
#     bootloader.elf / .bin / .map: sectors 0-1 at 0x08000000 (the link fails over 32 KB);
#     latpanel.elf / .bin / .map: the application at 0x0800C000 (the link fails over 48 KB);
#     latpanel-full.bin: what a blank chip gets at 0x08000000 (st-flash, openocd, QEMU's -kernel):
#     bootloader.bin padded with 0xFF to BOOT's 32 KB, the record sector (the 36-byte header of
#     latpanel.lpfw, 0xFF to RECORD's 16 KB), then latpanel.bin. Prints flash and RAM use of both.
#   BOARD=host: the executable latpanel (the simulator's device; its boot ROM runs firmware/src/boot).
#   Every board: latpanel.lpfw, the update image (protocol/FIRMWARE_IMAGE.md) of latpanel.bin
#     (stm32f4, load address ORIGIN(APP), 0x0800C000) or of the host executable (load address 0), packed by
#     `python -m latpanel.flash.pack` with the layout id from `latpanel layout check --json` and the
#     version from LP_FIRMWARE_VERSION in firmware/src/lp_core.h; prints its size and CRC.
# Included by the top-level Makefile, which defines PY, LATPANEL, BUILD and setup.
BOARD ?= stm32f4
LAYOUT ?= hw_layouts/hex256.json

FW_BOARDS := host stm32f4
FW_NAME := $(basename $(notdir $(LAYOUT)))
FW_OUT := $(BUILD)/firmware/$(BOARD)-$(FW_NAME)
FW_HEADER := $(FW_OUT)/lp_layout.h
# Sources and include folders of the board's targets, from firmware/components.json (each file is
# listed there once); read with the system's python3, so a plain `make` parses before any virtualenv.
fw_components = $(if $(filter $(BOARD),$(FW_BOARDS)),$(shell $(PYTHON) firmware/components.py $(1) $(2)))
FW_SRC := $(call fw_components,$(BOARD),sources)
FW_BOOT_SRC := $(if $(filter stm32f4,$(BOARD)),$(call fw_components,stm32f4_bootloader,sources))
FW_PORT_SRC := $(filter firmware/ports/$(BOARD)/%,$(FW_SRC))
FW_OBJ := $(patsubst %.c,$(FW_OUT)/obj/%.o,$(FW_SRC))
# The bootloader's objects are its own (boot-obj/): built with FW_BOOT_CFLAGS, its USB core CDC only.
FW_BOOT_OBJ := $(patsubst %.c,$(FW_OUT)/boot-obj/%.o,$(FW_BOOT_SRC))
FW_INC := -I$(FW_OUT) $(addprefix -I,$(call fw_components,$(BOARD),include) \
          $(if $(filter stm32f4,$(BOARD)),$(call fw_components,stm32f4_bootloader,include)))
FW_WARN := -std=c11 -Wall -Wextra -Werror

ifeq ($(BOARD),stm32f4)
FW_CC := arm-none-eabi-gcc
# The bootloader's write window is 1 here: the F405/407 has one flash bank, and while a byte is
# programmed a fetch from flash that misses the cache stalls, the receive interrupt's too, so
# bytes arriving then could overrun USART1. With W = 1 the host sends the next chunk only after the ACK, when the
# programming is done.
# The scan interrupt's functions (LP_PORT_SCAN_CODE, lp_port.h) run from SRAM: copied there with
# .data at start-up, they fetch without the flash's 5 wait states at 168 MHz (RM0090 3.5.1), which
# the ART cache hides for straight-line code but not for the scan's branches between files.
# LP_PORT_LINK_BREAKS stays 1 (lp_port.h): the application's USB link tells where bytes were lost
# (a HID report with a bad count); USART1 never does (the bootloader's take_break is false).
# LP_USB_WITH_VENDOR=0: OTG_FS has three IN endpoints besides EP0, CDC (two) and HID (one) take
# them all, so the vendor bulk interface is not built (firmware/ports/stm32f4/usb_otg_fs.c).
FW_CFLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -ffunction-sections \
             -fdata-sections $(FW_WARN) -DLP_BOOT_WRITE_WINDOW=1u -DLP_USB_WITH_VENDOR=0 \
             -D'LP_PORT_SCAN_CODE=__attribute__((section(".ramfunc")))' $(STM32_CFLAGS)
# The bootloader's USB device is CDC-ACM alone (LP_USB_WITH_HID=0, LP_USB_WITH_VENDOR=0): the
# smallest USB core, for the bootloader's flash budget (stm32f4_memory.ld); the tools that update a
# board use CDC (a tty). LP_STM32_BOOTLOADER: the shared files' bootloader variant (usb_otg_fs.c's
# identity, "latpanel bootloader").
FW_BOOT_CFLAGS := $(FW_CFLAGS) -DLP_USB_WITH_HID=0 -DLP_STM32_BOOTLOADER=1
FW_LDSCRIPT := firmware/ports/stm32f4/stm32f4.ld
FW_BOOT_LDSCRIPT := firmware/ports/stm32f4/boot.ld
FW_LDSCRIPTS := $(FW_LDSCRIPT) $(FW_BOOT_LDSCRIPT) firmware/ports/stm32f4/stm32f4_memory.ld
FW_LD_COMMON := $(FW_CFLAGS) -nostartfiles --specs=nano.specs -Wl,--gc-sections -Lfirmware/ports/stm32f4
FW_LDFLAGS := $(FW_LD_COMMON) -T$(FW_LDSCRIPT) -Wl,-Map=$(FW_OUT)/latpanel.map
FW_BOOT_LDFLAGS := $(FW_LD_COMMON) -T$(FW_BOOT_LDSCRIPT) -Wl,-Map=$(FW_OUT)/bootloader.map
FW_IMAGE := $(FW_OUT)/latpanel.elf
FW_PAYLOAD := $(FW_OUT)/latpanel.bin
FW_BOOT_IMAGE := $(FW_OUT)/bootloader.elf
FW_FULL := $(FW_OUT)/latpanel-full.bin
# ORIGIN and LENGTH (in bytes) of a region of the memory map: $(call FW_MAP,APP,ORIGIN).
FW_MEMORY_LD := firmware/ports/stm32f4/stm32f4_memory.ld
FW_MAP = $(shell sed -n 's/^ *$(1) *([a-z]*) *: *ORIGIN = \(0x[0-9A-Fa-f]*\), LENGTH = \([0-9]*\)K *$$/\1 \2/p' $(FW_MEMORY_LD) \
           | awk '{ print "$(2)" == "ORIGIN" ? $$1 : $$2 * 1024 }')
FW_LOAD_ADDRESS := $(call FW_MAP,APP,ORIGIN)
FW_BOOT_ADDRESS := $(call FW_MAP,BOOT,ORIGIN)
FW_BOOT_BYTES := $(call FW_MAP,BOOT,LENGTH)
FW_RECORD_BYTES := $(call FW_MAP,RECORD,LENGTH)
FW_APP_KB := $(shell echo $$(( $(call FW_MAP,APP,LENGTH) / 1024 )))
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
# for each way they can be wrong, a layout too large for the board's flash or RAM included
# (`latpanel layout check --board`, host/latpanel/layout/board_budget.py: its estimate, printed as
# SIZE; the linker's figures follow at the end). The header is replaced only when it changed, so
# an unchanged layout rebuilds nothing.
firmware: setup
	@case " $(FW_BOARDS) " in *" $(BOARD) "*) ;; \
	  *) echo "make firmware: unknown BOARD '$(BOARD)' (one of: $(FW_BOARDS))" >&2; exit 1;; esac
	@test -f "$(LAYOUT)" || { echo "make firmware: layout file '$(LAYOUT)' not found" >&2; exit 1; }
	@test -n "$(FW_PORT_SRC)" || { echo "make firmware: no port sources in firmware/ports/$(BOARD)/" >&2; exit 1; }
	@mkdir -p $(FW_OUT)
	@if ! err=$$($(LATPANEL) layout export "$(LAYOUT)" --format c -o $(FW_HEADER:.h=.new.h) 2>&1 >/dev/null); then \
	  rm -f $(FW_HEADER:.h=.new.h); rmdir $(FW_OUT) 2>/dev/null; \
	  echo "make firmware: $(LAYOUT) is not a valid layout: $$(echo "$$err" | head -n 1 | sed 's/^latpanel: error: //')" >&2; \
	  exit 1; \
	fi
	@if ! out=$$($(LATPANEL) layout check "$(LAYOUT)" --board $(BOARD) 2>&1); then \
	  rm -f $(FW_HEADER:.h=.new.h); rmdir $(FW_OUT) 2>/dev/null; \
	  msg=$$(echo "$$out" | sed -n 's/^latpanel: error: //p' | head -n 1); \
	  echo "make firmware: $${msg:-$$(echo "$$out" | tail -n 1)}" >&2; \
	  exit 1; \
	fi; \
	echo "$$out" | sed -n 's/^latpanel: warning: /make firmware: warning: /p' >&2; \
	echo "  SIZE $$(echo "$$out" | tail -n 1)"
	@if cmp -s $(FW_HEADER:.h=.new.h) $(FW_HEADER); then rm -f $(FW_HEADER:.h=.new.h); \
	else mv $(FW_HEADER:.h=.new.h) $(FW_HEADER); echo "  GEN  $(FW_HEADER)"; fi
	@$(MAKE) --no-print-directory fw-image BOARD=$(BOARD) LAYOUT=$(LAYOUT)

$(FW_HEADER):
	@echo "make firmware: $@ is missing; build with make firmware BOARD=$(BOARD) LAYOUT=$(LAYOUT)" >&2; exit 1

$(FW_OUT)/obj/%.o: %.c $(FW_HEADER) firmware/firmware.mk
	@mkdir -p $(@D)
	@echo "  CC   $<"
	@$(FW_CC) $(FW_CFLAGS) $(FW_INC) -MMD -MP -c $< -o $@

$(FW_OUT)/boot-obj/%.o: %.c $(FW_HEADER) firmware/firmware.mk
	@mkdir -p $(@D)
	@echo "  CC   $< (bootloader)"
	@$(FW_CC) $(FW_BOOT_CFLAGS) $(FW_INC) -MMD -MP -c $< -o $@

-include $(sort $(FW_OBJ:.o=.d) $(FW_BOOT_OBJ:.o=.d))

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
# Sizes from the section table: flash = what the .bin holds, RAM = .data + .bss + .noinit + the
# stack reserve (the goal counts all of it).
FW_SIZES = arm-none-eabi-size -A $(1) | awk -v what='$(2)' ' \
	  $$1 == ".text" || $$1 == ".ARM.exidx" { flash += $$2 } \
	  $$1 == ".data" { flash += $$2; ram += $$2 } \
	  $$1 == ".bss" || $$1 == ".noinit" { ram += $$2 } \
	  $$1 == ".stack" { stack = $$2; ram += $$2 } \
	  END { printf "%s, RAM %d B of 128 KB (includes %d B stack)\n", sprintf(what, flash), ram, stack }'

# 0xFF, the erased value, as padding: the full image writes sectors 0 and 1 as they would be
# after the bootloader itself wrote them.
fw-image: $(FW_IMAGE) $(FW_BOOT_IMAGE) fw-lpfw
	@arm-none-eabi-size $(FW_BOOT_IMAGE) $(FW_IMAGE)
	@$(call FW_SIZES,$(FW_IMAGE),application: flash %d B of its $(FW_APP_KB) KB at $(FW_LOAD_ADDRESS))
	@$(call FW_SIZES,$(FW_BOOT_IMAGE),bootloader: flash %d B of its $(shell echo $$(($(FW_BOOT_BYTES) / 1024))) KB at $(FW_BOOT_ADDRESS))
	@test -n "$(FW_BOOT_BYTES)" -a -n "$(FW_RECORD_BYTES)" || { echo "make firmware: no BOOT or RECORD region in $(FW_MEMORY_LD)" >&2; exit 1; }
	@# a negative count would make head copy /dev/zero without end: checked first
	@pad() { test "$$1" -ge 0 || { echo "make firmware: $$2 larger than its region" >&2; return 1; }; \
	         head -c "$$1" /dev/zero | tr '\000' '\377'; }; \
	  boot=$$(stat -c %s $(FW_OUT)/bootloader.bin); \
	  { cat $(FW_OUT)/bootloader.bin && pad $$(($(FW_BOOT_BYTES) - boot)) bootloader.bin && head -c 36 $(FW_LPFW) && \
	    pad $$(($(FW_RECORD_BYTES) - 36)) "the record" && cat $(FW_PAYLOAD); } > $(FW_FULL).tmp \
	  && mv $(FW_FULL).tmp $(FW_FULL) || { rm -f $(FW_FULL).tmp; exit 1; }
	@echo "firmware: $(FW_OUT)/latpanel.elf, latpanel.bin (at $(FW_LOAD_ADDRESS)), latpanel.lpfw, bootloader.elf, bootloader.bin (at $(FW_BOOT_ADDRESS)), latpanel-full.bin (at $(FW_BOOT_ADDRESS), $$(stat -c %s $(FW_FULL)) B)"

$(FW_IMAGE): $(FW_OBJ) $(FW_LDSCRIPTS)
	@echo "  LD   $@"
	@$(FW_CC) $(FW_LDFLAGS) $(FW_OBJ) -o $@
	@arm-none-eabi-objcopy -O binary -j .text -j .ARM.exidx -j .data $@ $(FW_OUT)/latpanel.bin

$(FW_BOOT_IMAGE): $(FW_BOOT_OBJ) $(FW_LDSCRIPTS)
	@echo "  LD   $@"
	@$(FW_CC) $(FW_BOOT_LDFLAGS) $(FW_BOOT_OBJ) -o $@
	@arm-none-eabi-objcopy -O binary -j .text -j .ARM.exidx -j .data $@ $(FW_OUT)/bootloader.bin
else
fw-image: $(FW_IMAGE) fw-lpfw
	@echo "firmware: $(FW_IMAGE), $(FW_LPFW)"

$(FW_IMAGE): $(FW_OBJ)
	@echo "  LD   $@"
	@$(FW_CC) $(FW_LDFLAGS) $(FW_OBJ) -o $@
endif

