/* Clock tree: 168 MHz SYSCLK from the 8 MHz HSE crystal through the main PLL
 * (M = 8, N = 336, P = 2; Q = 7: the VCO's 336 MHz / 7 is exactly 48 MHz for OTG_FS, usb_otg_fs.c),
 * AHB /1, APB1 /4 (42 MHz, timers 84 MHz), APB2 /2 (84 MHz), flash 5 wait states with prefetch and
 * caches.
 *
 * Every wait is bounded and carries on: no crystal -> the PLL from HSI (16 MHz RC, M = 16), a PLL
 * that does not lock -> HSI alone at 16 MHz on every bus. The result is in lp_stm32_clock, and the
 * rest of the port derives baud rate, SPI speed and timer prescalers from it.
 *
 * QEMU 7.2's netduinoplus2 leaves RCC, PWR and the flash interface unimplemented (reads 0,
 * writes ignored) while its timers count at a fixed 1 GHz. RCC_CR reading 0 cannot happen on
 * silicon (HSI is on and ready out of reset and nothing here turns it off), so that is taken as
 * "emulated": the timer clock is then measured against SysTick, which QEMU runs at its nominal
 * 168 MHz core clock, instead of trusting the register-derived value. */
#include "stm32f4_port.h"
#include "stm32f4_regs.h"

lp_stm32_clocks lp_stm32_clock;

#define HSE_WAIT 200000u   /* loop passes; at 16 MHz HSI about 50 ms (HSE start-up is ~2 ms) */
#define PLL_WAIT 100000u   /* PLL lock takes ~0.2 ms */
#define SWITCH_WAIT 10000u

static bool wait_set(volatile uint32_t *reg, uint32_t mask, uint32_t value, uint32_t passes)
{
    while (passes--) {
        if ((*reg & mask) == value) {
            return true;
        }
    }
    return false;
}

/* The timer clock in QEMU: TIM2 at prescaler 0 against SysTick on the core clock. */
static uint32_t measure_timer_hz(uint32_t core_hz)
{
    const uint32_t window = core_hz / 100u; /* 10 ms of SysTick */
    RCC->APB1ENR |= RCC_APB1ENR_TIM2;
    TIM2->CR1 = 0;
    TIM2->PSC = 0;
    TIM2->ARR = 0xFFFFFFFFu;
    TIM2->CNT = 0;
    TIM2->CR1 = TIM_CR1_CEN;
    SYSTICK->LOAD = 0x00FFFFFFu;
    SYSTICK->VAL = 0;
    SYSTICK->CTRL = 5u; /* processor clock, enabled, no interrupt */
    uint32_t t0 = TIM2->CNT;
    uint32_t last = SYSTICK->VAL, elapsed = 0;
    for (uint32_t passes = 0; elapsed < window && passes < 50000000u; passes++) {
        uint32_t now = SYSTICK->VAL;
        elapsed += (last - now) & 0x00FFFFFFu; /* counts down, 24 bits */
        last = now;
    }
    uint32_t ticks = TIM2->CNT - t0;
    SYSTICK->CTRL = 0;
    TIM2->CR1 = 0;
    if (elapsed < window || ticks == 0) {
        return 1000000000u; /* SysTick dead too: QEMU's documented timer clock */
    }
    uint32_t hz = (uint32_t)((uint64_t)ticks * core_hz / elapsed);
    /* TCG jitters the measurement by about 1 %: take the model's exact figure when it is that */
    return hz > 900000000u && hz < 1100000000u ? 1000000000u : hz;
}

bool lp_stm32_emulated(void)
{
    /* HSI is on and ready out of reset and nothing in either program turns it off */
    return (RCC->CR & (RCC_CR_HSION | RCC_CR_HSIRDY)) == 0;
}

void lp_stm32_clock_init(void)
{
    if (lp_stm32_emulated()) {
        lp_stm32_clock.source = LP_CLOCK_EMULATED;
        lp_stm32_clock.sysclk_hz = 168000000u;
        lp_stm32_clock.pclk1_hz = 42000000u;
        lp_stm32_clock.pclk2_hz = 84000000u;
        lp_stm32_clock.timclk_hz = measure_timer_hz(168000000u);
        return;
    }

    RCC->APB1ENR |= RCC_APB1ENR_PWR;
    PWR->CR |= PWR_CR_VOS; /* voltage scale 1: needed above 144 MHz */
    /* 5 wait states are right for 168 MHz at 2.7-3.6 V and merely slow at 16 MHz: set first. */
    FLASH_IF->ACR = 5u | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;

    RCC->CR |= RCC_CR_HSEON;
    bool hse = wait_set(&RCC->CR, RCC_CR_HSERDY, RCC_CR_HSERDY, HSE_WAIT);
    const uint32_t n = 336u, p_code = 0u /* /2 */, q = 7u;
    if (hse) {
        RCC->PLLCFGR = 8u | (n << 6) | (p_code << 16) | RCC_PLLCFGR_SRC_HSE | (q << 24);
    } else {
        RCC->CR &= ~RCC_CR_HSEON;
        RCC->PLLCFGR = 16u | (n << 6) | (p_code << 16) | (q << 24);
    }
    RCC->CFGR = (RCC->CFGR & ~0xFCF0u) | RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2; /* AHB /1 */
    RCC->CR |= RCC_CR_PLLON;
    bool locked = wait_set(&RCC->CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY, PLL_WAIT);
    if (locked) {
        RCC->CFGR = (RCC->CFGR & ~RCC_CFGR_SW_MASK) | RCC_CFGR_SW_PLL;
        locked = wait_set(&RCC->CFGR, RCC_CFGR_SW_MASK << RCC_CFGR_SWS_SHIFT,
                          RCC_CFGR_SW_PLL << RCC_CFGR_SWS_SHIFT, SWITCH_WAIT);
    }
    if (locked) {
        lp_stm32_clock.source = hse ? LP_CLOCK_PLL_HSE : LP_CLOCK_PLL_HSI;
        lp_stm32_clock.sysclk_hz = 168000000u;
        lp_stm32_clock.pclk1_hz = 42000000u;
        lp_stm32_clock.pclk2_hz = 84000000u;
        lp_stm32_clock.timclk_hz = 84000000u; /* APB1 prescaler != 1: timers at 2 x PCLK1 */
    } else {
        /* stay on (or go back to) HSI with every prescaler at 1 */
        RCC->CFGR &= ~(RCC_CFGR_SW_MASK | 0xFCF0u);
        (void)wait_set(&RCC->CFGR, RCC_CFGR_SW_MASK << RCC_CFGR_SWS_SHIFT, 0, SWITCH_WAIT);
        RCC->CR &= ~RCC_CR_PLLON;
        lp_stm32_clock.source = LP_CLOCK_HSI;
        lp_stm32_clock.sysclk_hz = 16000000u;
        lp_stm32_clock.pclk1_hz = 16000000u;
        lp_stm32_clock.pclk2_hz = 16000000u;
        lp_stm32_clock.timclk_hz = 16000000u;
    }
}
