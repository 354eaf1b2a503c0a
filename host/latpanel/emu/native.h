/* The peripheral models written in C: GPIO A-C, TIM2/TIM3, SPI1, DMA2, IWDG, USART1, OTG_FS and the
 * System Control Space (NVIC, SysTick, SCB), with exception entry and return (native_cpu.c) and the pin
 * board (native_board.c): everything the firmware touches every few microseconds of emulated time.
 * A Python call per register access, exception or pin change (10-20 us of the host's time each)
 * made the emulator a hundred times slower than the chip. The RCC, PWR and FLASH interface stay
 * Python (latpanel/emu/stm32f4/): the firmware touches them at start-up and during updates.
 *
 * One lp_native holds every C model and what they share with the machine (latpanel/emu/native.py
 * mirrors `lp_native_shared`, the prefix of this structure, in ctypes):
 * - time: now_ps at `counted` cycles of the block counter, cycle_ps per core cycle (the machine
 *   keeps them; a C register access brings them up to the counter's cycles first, as the machine's
 *   _sync does);
 * - the run's horizon (where the machine ends its run) and the earliest change of the Python
 *   models (py_due_ps): an access at or after either hands over to the machine (catch_up), which
 *   delivers every model's changes in time order; changes of the C models alone are delivered here
 *   (native_due_ps), also in time order;
 * - the clocks the models count in (APB1 timer clock, PCLK2, HCLK), set by the machine from the RCC
 *   model;
 * - callbacks into Python: an interrupt line's level (the tests' fake machine only: with a CPU the
 *   lines go to the NVIC here), catch_up, the trace buffer full, a fault (a configuration no model
 *   covers: the machine stops with its message), SYSRESETREQ, the watchdog's reset, USART1's sent
 *   bytes buffer full and its receive ring running low;
 * - the pin trace, buffered: pin changes and SPI transfers in time order, drained into the pin
 *   board in C and into latpanel.emu.trace.Trace's subscribers, if any.
 *
 * Each model's semantics are documented in its own file and cite RM0090 as the Python models did
 * (native_gpio.c, native_tim.c, native_spi.c, native_dma.c, native_iwdg.c, native_usart.c,
 * native_scs.c, native_otg_fs.c). The Unicorn MMIO callbacks and the delivery are in native_bus.c. No allocation:
 * everything is in the lp_native the machine owns. */
#ifndef LP_NATIVE_H
#define LP_NATIVE_H

#include <stdint.h>

#define LP_NEVER UINT64_MAX
#define PS_PER_S 1000000000000ull

enum { LP_GPIOA, LP_GPIOB, LP_GPIOC, LP_TIM2, LP_TIM3, LP_SPI1, LP_DMA2, LP_IWDG, LP_USART1, LP_SCS, LP_OTG_FS,
       LP_MODELS };

#define LP_TRACE_ENTRIES 4096u
#define LP_TRACE_BITS (1u << 20) /* bits of SPI transfers, one byte each (0/1): the longest burst (65535 bytes) fits */
#define LP_FAULT_BYTES 240u

enum { LP_TRACE_PIN = 0, LP_TRACE_SHIFT = 1 };

typedef struct {
    uint64_t t_ps;       /* a pin's change; a transfer's first bit */
    uint64_t ps_per_bit; /* a transfer's bit time */
    uint32_t kind;       /* LP_TRACE_PIN, LP_TRACE_SHIFT */
    uint32_t port;       /* pin: 0 = A, 1 = B, 2 = C */
    uint32_t pin, level; /* pin: 0..15, 0/1 */
    uint32_t offset, nbits; /* shift: bits[offset .. offset + nbits) of the trace's bit buffer */
} lp_trace_entry;

typedef struct lp_native lp_native;

typedef void (*lp_irq_fn)(int number, int level);
typedef void (*lp_void_fn)(void);

typedef struct {
    /* time (the machine's) */
    uint64_t now_ps, counted, cycle_ps;
    uint64_t horizon_ps;    /* the run ends here */
    uint64_t py_due_ps;     /* the earliest next_change() of the Python models */
    uint64_t native_due_ps; /* the earliest change of the C models */
    uint64_t native_event_ps; /* and their earliest event (an interrupt line may rise) */
    uint64_t *cycles;       /* the block counter's cycles and limit (NULL: no CPU, time set by the caller) */
    uint64_t *limit;
    /* clocks (the RCC model's, set by the machine) */
    uint64_t apb1_timer_hz, pclk2_hz, hclk_hz;
    /* memory a DMA stream reads and writes */
    uint8_t *sram;
    uint64_t sram_base, sram_size;
    const uint8_t *flash;
    uint64_t flash_base, flash_size;
    /* callbacks into the machine */
    lp_irq_fn irq;
    lp_void_fn catch_up, trace_full, fault, system_reset, watchdog_reset, tx_full, rx_low;
    /* the pin trace */
    uint64_t trace_count, trace_bits, trace_lost;
    lp_trace_entry trace[LP_TRACE_ENTRIES];
    uint8_t bits[LP_TRACE_BITS];
    char fault_message[LP_FAULT_BYTES];
    uint64_t accesses; /* register accesses the C models answered (for the benches) */
} lp_native_shared;

#include "native_gpio.h"
#include "native_tim.h"
#include "native_spi.h"
#include "native_dma.h"
#include "native_iwdg.h"
#include "native_usart.h"
#include "native_scs.h"
#include "native_otg_fs.h"
#include "native_cpu.h"

typedef struct {
    lp_native *n;
    int model;
} lp_mmio_context;

struct lp_native {
    lp_native_shared s;
    lp_mmio_context mmio[LP_MODELS]; /* the Unicorn MMIO callbacks' user data, one per model */
    lp_gpio gpio[3];
    lp_tim tim[2]; /* TIM2, TIM3 */
    lp_spi spi1;
    lp_dma dma2;
    lp_iwdg iwdg;
    lp_usart usart1;
    lp_scs scs;
    lp_otg_fs otg_fs;
    lp_cpu cpu;
    int irq_level[128]; /* the last level each line was given */
};

/* ---- what the models use (native_bus.c) */
uint64_t lp_now(lp_native *n);                        /* the time of the access or event being handled */
void lp_irq(lp_native *n, int number, int level);     /* a line's level (passed on when it changes) */
void lp_trace_pin(lp_native *n, int port, int pin, int level, uint64_t t_ps);
/* a transfer of nbits bits, bit k = (data[k / 8] >> (lsb_first ? k % 8 : 7 - k % 8)) & 1 */
void lp_trace_shift(lp_native *n, const uint8_t *data, uint32_t nbytes, int lsb_first, uint64_t t0_ps,
                    uint64_t ps_per_bit);
void lp_fault(lp_native *n, const char *message);     /* an unmodelled configuration: the run stops */
void lp_stop_soon(lp_native *n);                      /* end the run at the next block (an interrupt may be due) */
uint64_t lp_ceil_div(uint64_t a, uint64_t b);
uint32_t lp_merge_write(uint32_t old, uint32_t offset, uint32_t size, uint32_t value);
uint32_t lp_lane(uint32_t word, uint32_t offset, uint32_t size);

/* ---- the models' entry points (one set per model; native_bus.c dispatches on the model number) */
void lp_gpio_reset(lp_native *n, int port);
uint32_t lp_gpio_read(lp_native *n, int port, uint32_t offset, uint32_t size);
void lp_gpio_write(lp_native *n, int port, uint32_t offset, uint32_t size, uint32_t value);
void lp_gpio_refresh(lp_native *n, int port, int pin, uint64_t t_ps);
void lp_gpio_init(lp_native *n, int port); /* wiring: no timer connected, nothing applied from outside */
void lp_gpio_connect_timer(lp_native *n, int port, int pin, int af, int which, int channel);
void lp_gpio_drive(lp_native *n, int port, int pin, int level); /* from outside the chip, -1: released */

void lp_tim_reset(lp_native *n, int which);
uint32_t lp_tim_read(lp_native *n, int which, uint32_t offset, uint32_t size);
void lp_tim_write(lp_native *n, int which, uint32_t offset, uint32_t size, uint32_t value);
void lp_tim_advance(lp_native *n, int which, uint64_t t_ps);
uint64_t lp_tim_next_event(lp_native *n, int which);
uint64_t lp_tim_next_change(lp_native *n, int which);
int lp_tim_channel_level(lp_native *n, int which, int channel); /* -1: not driven */
void lp_tim_init(lp_native *n, int which); /* 0: TIM2, 1: TIM3; its width, IRQ, no outputs */
void lp_tim_connect_output(lp_native *n, int which, int channel, int port, int pin);

void lp_spi_reset(lp_native *n);
uint32_t lp_spi_read(lp_native *n, uint32_t offset, uint32_t size);
void lp_spi_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value);
void lp_spi_advance(lp_native *n, uint64_t t_ps);
uint64_t lp_spi_next_event(lp_native *n);
uint64_t lp_spi_next_change(lp_native *n);

void lp_dma_reset(lp_native *n);
uint32_t lp_dma_read(lp_native *n, uint32_t offset, uint32_t size);
void lp_dma_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value);
void lp_dma_advance(lp_native *n, uint64_t t_ps);
uint64_t lp_dma_next_event(lp_native *n);
uint64_t lp_dma_next_change(lp_native *n);

void lp_iwdg_reset(lp_native *n);
uint32_t lp_iwdg_read(lp_native *n, uint32_t offset, uint32_t size);
void lp_iwdg_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value);
void lp_iwdg_advance(lp_native *n, uint64_t t_ps);
uint64_t lp_iwdg_next_event(lp_native *n);

void lp_usart_reset(lp_native *n);
uint32_t lp_usart_read(lp_native *n, uint32_t offset, uint32_t size);
void lp_usart_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value);
void lp_usart_advance(lp_native *n, uint64_t t_ps);
uint64_t lp_usart_next_event(lp_native *n);
uint64_t lp_usart_next_change(lp_native *n);

void lp_otg_reset(lp_native *n);
uint32_t lp_otg_read(lp_native *n, uint32_t offset, uint32_t size);
void lp_otg_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value);
void lp_otg_advance(lp_native *n, uint64_t t_ps);

void lp_scs_reset(lp_native *n);
uint32_t lp_scs_read(lp_native *n, uint32_t offset, uint32_t size); /* offset from 0xE000E000 */
void lp_scs_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value);
void lp_scs_advance(lp_native *n, uint64_t t_ps);
uint64_t lp_scs_next_event(lp_native *n);
uint32_t lp_scs_vtor(lp_native *n);
/* exception numbers: 16 + n is IRQ n */
void lp_nvic_level(lp_native *n, int number, int level);
int lp_nvic_anything_pending(lp_native *n);
int lp_nvic_highest_pending(lp_native *n); /* -1: none */
int lp_nvic_group_priority(lp_native *n, int number);
int lp_nvic_group_priority_of(lp_native *n, uint32_t priority);
void lp_nvic_activate(lp_native *n, int number);
void lp_nvic_deactivate(lp_native *n, int number);

#endif
