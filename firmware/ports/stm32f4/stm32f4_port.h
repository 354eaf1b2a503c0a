/* Internal interface between the files of the STM32F4 port (not seen by the core). */
#ifndef STM32F4_PORT_H
#define STM32F4_PORT_H

#include <stdbool.h>
#include <stdint.h>

/* What the clock tree came up as (clock.c). Every wait there is bounded: a missing crystal falls
 * back to the PLL from HSI, a PLL that does not lock to HSI at 16 MHz, and the board carries on. */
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

/* Link counters (port.c): nothing is dropped silently; readable with a debugger. */
typedef struct {
    uint32_t rx_bytes;     /* bytes received into the ring */
    uint32_t rx_dropped;   /* bytes dropped because the ring was full */
    uint32_t rx_overruns;  /* USART overruns (a byte lost in the hardware, ISR too late) */
    uint32_t rx_errors;    /* framing or noise errors on received bytes */
    uint32_t tx_timeouts;  /* writes abandoned because TXE never came */
} lp_stm32_link_counters;
extern volatile lp_stm32_link_counters lp_stm32_link;

typedef struct {
    uint32_t ipsr, cfsr, hfsr;
} lp_stm32_fault_record;
extern volatile lp_stm32_fault_record lp_stm32_last_fault;

/* port.c: peripherals up (after the clock), the scan timer started (after lp_core_init). */
void lp_stm32_board_init(void);
void lp_stm32_scan_start(void);

/* interrupt handlers (vector table in startup.c) */
void lp_stm32_tim3_irq(void);
void lp_stm32_usart1_irq(void);
void lp_stm32_systick_irq(void);

#endif /* STM32F4_PORT_H */
