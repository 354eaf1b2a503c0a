/* Internal interface between the files of the STM32F4 port (not seen by the core).
 *
 * Two programs are linked from these files (README.md): the bootloader in sectors 0-1
 * (boot_main.c + clock, link, timebase, flash, system, runtime, the USB device) and the application
 * at 0x0800C000
 * (startup.c, main.c, drive.c + the same shared files). */
#ifndef STM32F4_PORT_H
#define STM32F4_PORT_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* ---- clock.c ---- */

/* What the clock tree came up as. Every wait there is bounded: a missing crystal falls back to the
 * PLL from HSI, a PLL that does not lock to HSI at 16 MHz, and the board carries on. */
typedef enum {
    LP_CLOCK_PLL_HSE = 0, /* the goal: 168 MHz from the 8 MHz crystal */
    LP_CLOCK_PLL_HSI = 1, /* no crystal: 168 MHz from the 16 MHz RC oscillator (+-1 %) */
    LP_CLOCK_HSI = 2,     /* the PLL did not lock: 16 MHz RC, every bus at 16 MHz */
    LP_CLOCK_EMULATED = 3 /* no RCC (QEMU 7.2 netduinoplus2): timers measured, see clock.c */
} lp_clock_source;

typedef struct {
    lp_clock_source source;
    uint32_t sysclk_hz;  /* core and AHB */
    uint32_t pclk1_hz;   /* APB1: TIM2, TIM3, IWDG bus */
    uint32_t pclk2_hz;   /* APB2: USART1, SPI1 */
    uint32_t timclk_hz;  /* what TIM2/TIM3 count at with prescaler 0 */
} lp_stm32_clocks;

extern lp_stm32_clocks lp_stm32_clock;
void lp_stm32_clock_init(void);
/* True under QEMU 7.2 (RCC reads 0). Valid at any time, also before lp_stm32_clock_init: the
 * bootloader decides before it touches the clock tree. */
bool lp_stm32_emulated(void);

/* ---- timebase.c: TIM2 at 1 MHz is lp_port_micros (after the clock) ---- */
void lp_stm32_micros_init(void);

/* ---- link.c: USART1 (after the clock and the timebase) ---- */
void lp_stm32_link_init(void);
/* USART1's byte stream: the received bytes from the ring (lp_port_link_read's contract), the
 * polled transmit (lp_port_link_write's). lp_port_link_* (link.c) are these, unless the
 * links (links.c, both programs) are set in lp_stm32_link_other: then they go there. */
size_t lp_stm32_usart_read(uint8_t *buf, size_t max);
size_t lp_stm32_usart_write(const uint8_t *buf, size_t len);
typedef struct {
    size_t (*read)(uint8_t *buf, size_t max);
    size_t (*write)(const uint8_t *buf, size_t len);
    bool (*take_break)(void);
    void (*drain)(void); /* before a reset: bounded, until the host has the last reply */
} lp_stm32_link_ops;
extern const lp_stm32_link_ops *lp_stm32_link_other; /* NULL: USART1 alone (no USB host) */
/* Received bytes wait in the ring. */
bool lp_stm32_link_rx_pending(void);
/* Waits (bounded) until the last queued byte has left the wire, before a reset cuts it off: the
 * links' drain first when they are set (USB: links.c), then USART1's. */
void lp_stm32_link_drain(void);

/* Link counters: nothing is dropped silently; readable with a debugger. */
typedef struct {
    uint32_t rx_bytes;     /* bytes received into the ring */
    uint32_t rx_held;      /* times the ring was full: the byte waited in DR (receive interrupt only) */
    uint32_t rx_overruns;  /* USART overruns (a byte lost in the hardware, ISR too late; interrupt only) */
    uint32_t rx_errors;    /* framing or noise errors on received bytes */
    uint32_t tx_timeouts;  /* writes abandoned because TXE never came */
} lp_stm32_link_counters;
extern volatile lp_stm32_link_counters lp_stm32_link;

/* ---- usb_otg_fs.c (both programs; the bootloader's core is CDC only): the OTG_FS device driver
 * under the USB core ---- */
/* After the clock and the timebase: the core (lp_usb_init) and OTG_FS brought up and connected,
 * when the PLL runs from the crystal (else USB stays off; see usb_otg_fs.c). */
void lp_stm32_usb_init(void);
/* The main loop's, when lp_stm32_usb_attention: the controller's events delivered to the USB core
 * (lp_usb_dcd.h's one context). */
void lp_stm32_usb_poll(void);
/* Work waits on USB: set by the controller's interrupt (whose line stays masked until the poll)
 * and by links.c when a USB read gave bytes (more may wait in the core's slots); cleared by the
 * poll. One byte, because the idle main loop reads it at every scan slot (main.c). */
extern volatile bool lp_stm32_usb_attention;
/* The USB core is configured (a host may send): kept by the poll, read by links.c. */
extern bool lp_stm32_usb_configured;
typedef struct {
    uint32_t resets;   /* USB resets (GINTSTS.USBRST) */
    uint32_t setups;   /* SETUPs handed to the core */
    uint32_t dropped;  /* packets or completions nobody had armed for (a host off the protocol) */
    uint32_t refused;  /* lp_dcd_* calls for endpoints the controller does not have (a bug) */
    uint32_t timeouts; /* waits on the core that ran out (a NAK, disable or flush not taking effect) */
} lp_stm32_usb_counters;
extern volatile lp_stm32_usb_counters lp_stm32_usb;

/* ---- links.c (both programs): lp_port_link_* over USART1 and USB ---- */
/* Puts the two links in lp_stm32_link_other while USB is in use (configured, or the link replies
 * go to), takes them out when it is not: usb_otg_fs.c calls it after each poll. */
void lp_stm32_links_update(void);

/* ---- drive.c (application only): panel pins, SPI1 fed by DMA2, the TIM3/SysTick scan slots ---- */
void lp_stm32_drive_init(void);
void lp_stm32_scan_start(void); /* after lp_core_init */

/* ---- runtime.c: memory set-up and fault handlers, shared by both programs ---- */
void lp_stm32_init_memory(void); /* .data copied, .bss zeroed */
void lp_stm32_default_handler(void);
void lp_stm32_hard_fault_handler(void);

typedef struct {
    uint32_t ipsr, cfsr, hfsr;
} lp_stm32_fault_record;
extern volatile lp_stm32_fault_record lp_stm32_last_fault;

/* ---- system.c ---- */
/* While held, lp_port_watchdog_kick does nothing (so does not start the IWDG): the bootloader's
 * reset-path decision kicks through lp_image's CRC loop, and the application must not inherit a
 * running watchdog from it. */
void lp_stm32_watchdog_hold(bool hold);

/* ---- what the two programs agree on (system.c, boot_main.c, the linker scripts) ---- */

/* The bootloader's signature at a fixed address in sector 0 (LP_STM32_BOOT_SIGNATURE in
 * stm32f4_memory.ld): how the application knows a bootloader is there to reset into. */
typedef struct {
    uint32_t magic;   /* LP_STM32_BOOT_MAGIC */
    uint32_t version; /* LP_BOOT_VERSION of the bootloader that is installed */
    uint32_t check;   /* ~magic: an erased (0xFF) or zeroed sector never passes */
} lp_stm32_boot_signature;
#define LP_STM32_BOOT_MAGIC 0x4C42504Cu /* "LPBL" */
extern const lp_stm32_boot_signature lp_stm32_boot_signature_at; /* the address, from the linker */

/* The boot request: two words in .noinit RAM (the same address in both programs) that a system
 * reset keeps. Only this exact pair counts: a power-on leaves garbage there. */
#define LP_STM32_BOOT_REQUEST 0x51455242u /* "BREQ" */
extern volatile uint32_t lp_stm32_boot_request[2];

/* The application's vector table, the first words of the slot (ORIGIN(APP), stm32f4_memory.ld). */
extern const uint32_t lp_stm32_app_vectors[];
/* The record sector (ORIGIN(RECORD)): the start of lp_port_flash_*'s region (flash.c). */
extern const uint8_t lp_stm32_record_sector;

/* interrupt handlers (the vector tables in startup.c and boot_main.c) */
void lp_stm32_tim3_irq(void);
void lp_stm32_usart1_irq(void);
void lp_stm32_otg_fs_irq(void);
void lp_stm32_systick_irq(void);

#endif /* STM32F4_PORT_H */
