/* lp_port.h for the STM32F405/407, register level (RM0090), no vendor HAL.
 *
 * Pins (one drive connector; see README.md):
 *   PA9  USART1_TX, PA10 USART1_RX (AF7)          link to the host, 8N1, LP_STM32_BAUD
 *   PA5  SPI1_SCK = CLK, PA7 SPI1_MOSI = DATA (AF5) shift chain, LSB first, 21 MHz at 168 MHz
 *   PB1  LAT (GPIO, active high pulse)
 *   PB0  OE  (TIM3_CH3, AF2, active low)           timed in hardware by TIM3 in one-pulse mode
 *   PC0..PC7  address lines A.. then module select bits (GPIO)
 * Timers: TIM2 (32 bit) counts microseconds; TIM3 times each output-enable pulse and its update
 * interrupt calls lp_core_scan_step. USART1's receive interrupt fills a ring buffer. */
#include <string.h>

#include "lp_core.h"
#include "lp_port.h"
#include "stm32f4_port.h"
#include "stm32f4_regs.h"

#ifndef LP_STM32_BAUD
#define LP_STM32_BAUD 2000000u
#endif
#ifndef LP_STM32_RX_RING
#define LP_STM32_RX_RING 4096u /* bytes, a power of two: 20 ms at 2 Mbaud */
#endif
#if (LP_STM32_RX_RING & (LP_STM32_RX_RING - 1u)) != 0
#error "LP_STM32_RX_RING must be a power of two"
#endif

/* When a scan step starts no slot at all, the scan still advances after this long (dark). */
#define IDLE_STEP_NS 1000000u

/* interrupt priorities (lower = more urgent): the receive ring must never miss a byte behind a
 * scan step that shifts a long chain */
#define PRIO_USART1 0x40u
#define PRIO_TIM3 0x80u

volatile lp_stm32_link_counters lp_stm32_link;

/* ---------------------------------------------------------------- GPIO ---- */

static void gpio_mode(gpio_regs *port, unsigned pin, unsigned mode, unsigned af)
{
    port->MODER = (port->MODER & ~(3u << (2 * pin))) | (mode << (2 * pin));
    port->OSPEEDR |= 3u << (2 * pin); /* very high speed: clean edges on the chain */
    if (mode == 2u) {
        volatile uint32_t *afr = &port->AFR[pin >> 3];
        *afr = (*afr & ~(0xFu << (4 * (pin & 7u)))) | (af << (4 * (pin & 7u)));
    }
}
#define GPIO_OUT 1u
#define GPIO_AF 2u

#define PIN_OE 0u  /* PB0 */
#define PIN_LAT 1u /* PB1 */
#define ADDRESS_MASK 0xFFu /* PC0..PC7 */

/* ---------------------------------------------------------------- link ---- */

static uint8_t rx_ring[LP_STM32_RX_RING];
static volatile uint32_t rx_head; /* written by the ISR only */
static volatile uint32_t rx_tail; /* written by lp_port_link_read only */

void lp_stm32_usart1_irq(void)
{
    /* Bounded: at most a few bytes can be pending (QEMU hands over one per DR read). */
    for (unsigned n = 0; n < 8u; n++) {
        uint32_t sr = USART1->SR;
        if (!(sr & (USART_SR_RXNE | USART_SR_ORE))) {
            break;
        }
        uint8_t byte = (uint8_t)USART1->DR; /* SR then DR read also clears ORE, FE, NF */
        if (sr & USART_SR_ORE) {
            lp_stm32_link.rx_overruns++;
        }
        if (sr & (USART_SR_FE | USART_SR_NF)) {
            lp_stm32_link.rx_errors++;
        }
        uint32_t head = rx_head, next = (head + 1u) & (LP_STM32_RX_RING - 1u);
        if (next == rx_tail) {
            lp_stm32_link.rx_dropped++;
        } else {
            rx_ring[head] = byte;
            rx_head = next;
            lp_stm32_link.rx_bytes++;
        }
    }
}

size_t lp_port_link_read(uint8_t *buf, size_t max)
{
    size_t n = 0;
    uint32_t tail = rx_tail;
    const uint32_t head = rx_head;
    while (n < max && tail != head) {
        buf[n++] = rx_ring[tail];
        tail = (tail + 1u) & (LP_STM32_RX_RING - 1u);
    }
    rx_tail = tail;
    return n;
}

size_t lp_port_link_write(const uint8_t *buf, size_t len)
{
    /* Polled: TXE comes within one byte time (5 us at 2 Mbaud); QEMU keeps TXE set. Reception
     * goes on meanwhile in the interrupt. A TXE that never comes costs 2 ms, once per call. */
    for (size_t i = 0; i < len; i++) {
        uint32_t start = lp_port_micros();
        while (!(USART1->SR & USART_SR_TXE)) {
            if (lp_port_micros() - start > 2000u) {
                lp_stm32_link.tx_timeouts++;
                return i;
            }
        }
        USART1->DR = buf[i];
    }
    return len;
}

static void usart1_init(void)
{
    RCC->APB2ENR |= RCC_APB2ENR_USART1;
    gpio_mode(GPIOA, 9, GPIO_AF, 7);
    gpio_mode(GPIOA, 10, GPIO_AF, 7);
    GPIOA->PUPDR = (GPIOA->PUPDR & ~(3u << 20)) | (1u << 20); /* RX pull-up: idle high unplugged */
    const uint32_t pclk = lp_stm32_clock.pclk2_hz, baud = LP_STM32_BAUD;
    uint32_t cr1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    if (pclk / 16u >= baud) {
        USART1->BRR = (pclk + baud / 2u) / baud; /* 16x oversampling: BRR = USARTDIV * 16 */
    } else {
        uint32_t x8 = (2u * pclk + baud) / (2u * baud); /* 8x oversampling: USARTDIV * 8 */
        USART1->BRR = ((x8 & ~7u) << 1) | (x8 & 7u);
        cr1 |= USART_CR1_OVER8;
    }
    USART1->CR2 = 0;
    USART1->CR3 = 0;
    USART1->CR1 = cr1;
    nvic_enable(IRQ_USART1, PRIO_USART1);
}

/* ---------------------------------------------------------- panel drive ---- */

static uint32_t shift_ns_per_bit;

static void spi1_init(void)
{
    RCC->APB2ENR |= RCC_APB2ENR_SPI1;
    gpio_mode(GPIOA, 5, GPIO_AF, 5);
    gpio_mode(GPIOA, 7, GPIO_AF, 5);
    /* master, transmit only on one line (BIDIMODE | BIDIOE: no receive overruns), mode 0 (data
     * sampled on the rising edge, as shift-register LED drivers do), LSB first, PCLK2 / 4 */
    SPI1->CR1 = 0;
    SPI1->CR2 = 0;
    SPI1->CR1 = (1u << 15) | (1u << 14) | SPI_CR1_SSM | SPI_CR1_SSI | SPI_CR1_LSBFIRST |
                (1u << SPI_CR1_BR_SHIFT) | SPI_CR1_MSTR;
    SPI1->CR1 |= SPI_CR1_SPE;
    /* 4 PCLK2 cycles per bit, plus about one bit time per byte for the TXE refill */
    shift_ns_per_bit = (uint32_t)((4ull * 1000000000ull * 9u / 8u + lp_stm32_clock.pclk2_hz - 1u) /
                                  lp_stm32_clock.pclk2_hz);
}

uint32_t lp_port_shift_ns_per_bit(void)
{
    return shift_ns_per_bit;
}

static void spi_wait(uint32_t mask, uint32_t value)
{
    for (unsigned passes = 0; passes < 100000u; passes++) { /* bounded: a dead SPI is not a hang */
        if ((SPI1->SR & mask) == value) {
            return;
        }
    }
}

void lp_port_shift(const uint8_t *bits, size_t nbits)
{
    /* The SPI sends whole bytes, LSB first. When nbits is not a multiple of 8, pad zeros go out
     * first: they are pushed off the far end of the chain, and the data bits land where
     * lp_port.h says. Stream byte j = (bits[j] << pad) | (bits[j - 1] >> (8 - pad)). */
    const size_t nbytes = (nbits + 7u) / 8u;
    const unsigned pad = (unsigned)(nbytes * 8u - nbits);
    uint8_t prev = 0;
    for (size_t j = 0; j < nbytes; j++) {
        uint8_t cur = bits[j];
        uint8_t out = pad ? (uint8_t)((cur << pad) | (prev >> (8u - pad))) : cur;
        prev = cur;
        spi_wait(SPI_SR_TXE, SPI_SR_TXE);
        *(volatile uint8_t *)&SPI1->DR = out;
    }
}

void lp_port_latch(void)
{
    spi_wait(SPI_SR_TXE, SPI_SR_TXE); /* the last byte has left DR ... */
    spi_wait(SPI_SR_BSY, 0);          /* ... and the shift register */
    GPIOB->BSRR = 1u << PIN_LAT;
    (void)GPIOB->IDR; /* >= 20 ns high at 168 MHz */
    (void)GPIOB->IDR;
    GPIOB->BSRR = 1u << (PIN_LAT + 16u);
}

void lp_port_set_address(uint32_t row)
{
    row &= ADDRESS_MASK;
    GPIOC->BSRR = row | ((~row & ADDRESS_MASK) << 16);
}

/* TIM3 times one bit-plane slot in one-pulse mode: CNT runs 0 .. ARR once (period_ns) and stops
 * at the update event, whose interrupt runs the next scan step. CH3 (OE) is in PWM mode 1, active
 * (OE low, LEDs on) while CNT < CCR3 = on ticks, so the row is lit first and dark for the rest of
 * the slot. CCR3 is preloaded: the on-time is loaded by UG at the start, and the 0 written after it
 * takes effect at the update event, so the output stays dark whenever the timer is stopped. */
static uint32_t scan_psc; /* base prescaler: ticks near 84 MHz */
static uint64_t scan_ticks_per_ns_q32;

static uint32_t ns_to_ticks(uint32_t ns)
{
    return (uint32_t)(((uint64_t)ns * scan_ticks_per_ns_q32 + (1ull << 31)) >> 32);
}

static void tim3_start(uint32_t on_ns, uint32_t period_ns)
{
    if (period_ns < on_ns) {
        period_ns = on_ns;
    }
    uint32_t period = ns_to_ticks(period_ns), on = ns_to_ticks(on_ns);
    uint32_t psc = scan_psc;
    if (period > 60000u) { /* long slots: a coarser prescaler, the same durations */
        uint32_t mul = period / 60000u + 1u;
        period /= mul;
        on /= mul;
        psc = (scan_psc + 1u) * mul - 1u;
        if (psc > 0xFFFFu) {
            psc = 0xFFFFu;
        }
    }
    if (period < 2u) {
        period = 2u;
    }
    if (on > period) {
        on = period;
    }
    TIM3->CR1 = TIM_CR1_URS | TIM_CR1_OPM; /* stopped */
    TIM3->PSC = psc;
    TIM3->ARR = period - 1u; /* ARR + 1 ticks per slot */
    TIM3->CCR3 = on;
    TIM3->EGR = TIM_EGR_UG; /* loads PSC and CCR3, CNT = 0; URS: no interrupt for it */
    TIM3->CCR3 = 0;         /* preload: dark from the end of this slot on */
    TIM3->SR = 0;
    TIM3->CR1 = TIM_CR1_URS | TIM_CR1_OPM | TIM_CR1_CEN;
}

/* Emulated (QEMU 7.2): its TIM model arms the update alarm at "now + (now + period)", so timer
 * interrupts come later and later; SysTick is modelled properly. There the slot is timed by
 * SysTick instead (nothing to light anyway), stretched EMU_STRETCH times so that TCG, which
 * runs the scan interrupt in real time, leaves the main loop enough of the CPU. */
#ifndef LP_STM32_EMU_STRETCH
#define LP_STM32_EMU_STRETCH 10u
#endif
#define SYSTICK_ON 7u /* processor clock, interrupt, enabled */
static bool scan_on_systick;

static void systick_start(uint32_t period_ns)
{
    uint64_t cycles = (uint64_t)period_ns * LP_STM32_EMU_STRETCH * (lp_stm32_clock.sysclk_hz / 1000000u) / 1000u;
    if (cycles < 64u) {
        cycles = 64u;
    }
    if (cycles > 0x00FFFFFFu) {
        cycles = 0x00FFFFFFu;
    }
    SYSTICK->CTRL = 0;
    SYSTICK->LOAD = (uint32_t)cycles - 1u;
    SYSTICK->VAL = 0;
    SYSTICK->CTRL = SYSTICK_ON;
}

static void slot_start(uint32_t on_ns, uint32_t period_ns)
{
    if (scan_on_systick) {
        systick_start(period_ns > on_ns ? period_ns : on_ns);
    } else {
        tim3_start(on_ns, period_ns);
    }
}

void lp_port_oe_pulse(uint32_t on_ns, uint32_t period_ns)
{
    slot_start(on_ns, period_ns);
}

bool lp_port_oe_busy(void)
{
    if (scan_on_systick) {
        return (SYSTICK->CTRL & 1u) != 0;
    }
    return (TIM3->CR1 & TIM_CR1_CEN) != 0;
}

static void scan_step(void)
{
    lp_core_scan_step();
    if (!lp_port_oe_busy()) {
        slot_start(0, IDLE_STEP_NS); /* the step started no slot: keep the scan alive, dark */
    }
}

void lp_stm32_tim3_irq(void)
{
    TIM3->SR = 0;
    TIM3->CR1 = TIM_CR1_URS | TIM_CR1_OPM; /* has stopped by itself (OPM): make sure */
    scan_step();
}

void lp_stm32_systick_irq(void)
{
    SYSTICK->CTRL = 0; /* one slot, one interrupt */
    scan_step();
}

static void scan_timer_init(void)
{
    RCC->APB1ENR |= RCC_APB1ENR_TIM3;
    const uint32_t clk = lp_stm32_clock.timclk_hz;
    scan_psc = (clk + 42000000u) / 84000000u;
    scan_psc = scan_psc ? scan_psc - 1u : 0u;
    const uint32_t tick_hz = clk / (scan_psc + 1u);
    scan_ticks_per_ns_q32 = ((uint64_t)tick_hz << 32) / 1000000000u;
    TIM3->CR1 = TIM_CR1_URS | TIM_CR1_OPM;
    TIM3->CCMR2 = (6u << 4) | (1u << 3); /* OC3M = PWM mode 1, OC3PE: CCR3 preloaded */
    TIM3->CCER = (1u << 8) | (1u << 9); /* CC3E, CC3P: active low */
    TIM3->CCR3 = 0;
    TIM3->EGR = TIM_EGR_UG;
    scan_on_systick = lp_stm32_clock.source == LP_CLOCK_EMULATED;
    TIM3->DIER = scan_on_systick ? 0u : TIM_DIER_UIE;
    TIM3->SR = 0;
    GPIOB->BSRR = 1u << PIN_OE; /* dark until the timer owns the pin */
    gpio_mode(GPIOB, PIN_OE, GPIO_OUT, 0);
    gpio_mode(GPIOB, PIN_OE, GPIO_AF, 2);
    nvic_enable(IRQ_TIM3, PRIO_TIM3);
    SHPR3_SYSTICK = PRIO_TIM3;
}

void lp_stm32_scan_start(void)
{
    slot_start(0, IDLE_STEP_NS); /* its end runs the first scan step */
}

/* ---------------------------------------------------------------- time ---- */

static void micros_init(void)
{
    RCC->APB1ENR |= RCC_APB1ENR_TIM2;
    TIM2->CR1 = TIM_CR1_URS;
    TIM2->PSC = lp_stm32_clock.timclk_hz / 1000000u - 1u;
    TIM2->ARR = 0xFFFFFFFFu; /* 32-bit counter: wraps at 2^32 us as lp_port.h asks */
    TIM2->EGR = TIM_EGR_UG;
    TIM2->CNT = 0;
    TIM2->CR1 = TIM_CR1_URS | TIM_CR1_CEN;
}

uint32_t lp_port_micros(void)
{
    return TIM2->CNT;
}

/* --------------------------------------------------------------- flash ---- */

/* The update region: sectors 4 (64 KB) and 5..11 (128 KB each), 0x08010000 to the end of flash.
 * Sectors 0 (boot) and 1..3 (this application) are never touched. */
#define REGION_BASE 0x08010000u
#define FLASH_END_1M 0x08100000u

static bool emulated(void)
{
    return lp_stm32_clock.source == LP_CLOCK_EMULATED;
}

size_t lp_port_flash_size(void)
{
    uint32_t end = FLASH_END_1M;
    if (!emulated()) { /* QEMU maps no system memory: reading it there would fault */
        uint32_t kb = *(volatile uint16_t *)0x1FFF7A22u; /* F_SIZE */
        if (kb == 512u || kb == 1024u) {
            end = 0x08000000u + kb * 1024u;
        }
    }
    return end - REGION_BASE;
}

/* sector of an offset in the region (4 + ...), and its start and size */
static int sector_of(uint32_t offset, uint32_t *start, uint32_t *size)
{
    if (offset < 0x10000u) {
        *start = 0;
        *size = 0x10000u;
        return 4;
    }
    uint32_t k = (offset - 0x10000u) / 0x20000u;
    *start = 0x10000u + k * 0x20000u;
    *size = 0x20000u;
    return 5 + (int)k;
}

static bool range_ok(uint32_t offset, uint32_t len)
{
    size_t size = lp_port_flash_size();
    return offset <= size && len <= size - offset;
}

static int flash_wait(uint32_t timeout_us)
{
    uint32_t start = lp_port_micros();
    while (FLASH_IF->SR & FLASH_SR_BSY) {
        if (lp_port_micros() - start > timeout_us) {
            return -3;
        }
    }
    uint32_t sr = FLASH_IF->SR;
    FLASH_IF->SR = sr & (FLASH_SR_ERRORS | FLASH_SR_EOP); /* write 1 to clear */
    return (sr & FLASH_SR_ERRORS) ? -3 : 0;
}

static void flash_unlock(void)
{
    if (FLASH_IF->CR & FLASH_CR_LOCK) {
        FLASH_IF->KEYR = FLASH_KEY1;
        FLASH_IF->KEYR = FLASH_KEY2;
    }
    FLASH_IF->SR = FLASH_SR_ERRORS | FLASH_SR_EOP;
}

static void flash_lock(void)
{
    FLASH_IF->CR = FLASH_CR_LOCK;
}

/* Erases whole sectors: offset and offset + len must be sector boundaries (-2 otherwise). */
int lp_port_flash_erase(uint32_t offset, uint32_t len)
{
    if (!range_ok(offset, len)) {
        return -1;
    }
    uint32_t start, size;
    (void)sector_of(offset, &start, &size);
    if (start != offset) {
        return -2;
    }
    if (len == 0) {
        return 0;
    }
    uint32_t end = offset + len;
    if (end != lp_port_flash_size()) {
        uint32_t s2, z2;
        (void)sector_of(end, &s2, &z2);
        if (s2 != end) {
            return -2;
        }
    }
    int rc = 0;
    flash_unlock();
    for (uint32_t at = offset; at < end && rc == 0; at += size) {
        int sector = sector_of(at, &start, &size);
        lp_port_watchdog_kick();
        FLASH_IF->CR = FLASH_CR_PSIZE_X8 | FLASH_CR_SER | ((uint32_t)sector << FLASH_CR_SNB_SHIFT);
        FLASH_IF->CR |= FLASH_CR_STRT;
        rc = flash_wait(8000000u); /* 128 KB at x8: 4 s max (datasheet) */
    }
    flash_lock();
    if (rc == 0) { /* verify: QEMU's flash interface does nothing, and says so here */
        for (uint32_t at = offset; at < end; at += 4u) {
            if (*(const volatile uint32_t *)(REGION_BASE + at) != 0xFFFFFFFFu) {
                return -4;
            }
        }
    }
    return rc;
}

int lp_port_flash_write(uint32_t offset, const uint8_t *data, uint32_t len)
{
    if (!range_ok(offset, len)) {
        return -1;
    }
    int rc = 0;
    flash_unlock();
    FLASH_IF->CR = FLASH_CR_PSIZE_X8 | FLASH_CR_PG; /* byte by byte: any alignment, any VDD */
    for (uint32_t i = 0; i < len && rc == 0; i++) {
        *(volatile uint8_t *)(REGION_BASE + offset + i) = data[i];
        dsb_isb();
        rc = flash_wait(1000u);
    }
    flash_lock();
    if (rc == 0 && memcmp((const void *)(REGION_BASE + offset), data, len) != 0) {
        return -4;
    }
    return rc;
}

int lp_port_flash_read(uint32_t offset, uint8_t *data, uint32_t len)
{
    if (!range_ok(offset, len)) {
        return -1;
    }
    memcpy(data, (const void *)(REGION_BASE + offset), len);
    return 0;
}

/* ------------------------------------------------------ reset, watchdog ---- */

uint16_t lp_port_board_id(void)
{
    return 2; /* STM32F405/407 (protocol/SPEC.md, INFO) */
}

__attribute__((noreturn)) void lp_port_reset(void)
{
    dsb_isb();
    SCB->AIRCR = SCB_AIRCR_RESET;
    dsb_isb();
    for (;;) {
    }
}

/* The IWDG starts at the first kick, so a core that never kicks is never reset by it. Once
 * started it cannot be stopped: LSI ~32 kHz / 64, reload 4095: about 8 s, longer than the
 * longest sector erase (during which the CPU stalls on the flash bus). */
static bool watchdog_started;

void lp_port_watchdog_kick(void)
{
    if (!watchdog_started) {
        IWDG->KR = 0x5555u; /* unlock PR, RLR */
        IWDG->PR = 4u;      /* /64 */
        IWDG->RLR = 4095u;
        IWDG->KR = 0xCCCCu; /* start */
        watchdog_started = true;
    }
    IWDG->KR = 0xAAAAu;
}

/* ---------------------------------------------------------------- init ---- */

void lp_stm32_board_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOA | RCC_AHB1ENR_GPIOB | RCC_AHB1ENR_GPIOC;
    (void)RCC->AHB1ENR; /* the clock is on two cycles after the write (errata 2.1.13) */
    micros_init();
    GPIOB->BSRR = (1u << PIN_OE) | (1u << (PIN_LAT + 16u)); /* OE high (dark), LAT low */
    gpio_mode(GPIOB, PIN_OE, GPIO_OUT, 0);
    gpio_mode(GPIOB, PIN_LAT, GPIO_OUT, 0);
    GPIOC->BSRR = ADDRESS_MASK << 16;
    for (unsigned pin = 0; pin < 8u; pin++) {
        gpio_mode(GPIOC, pin, GPIO_OUT, 0);
    }
    spi1_init();
    scan_timer_init();
    usart1_init();
}

/* The core's asserts: no printf in the firmware. Park with the location for a debugger. */
volatile const char *lp_stm32_assert_file;
volatile int lp_stm32_assert_line;

__attribute__((noreturn)) void __assert_func(const char *file, int line, const char *func, const char *expr)
{
    (void)func;
    (void)expr;
    __asm__ volatile("cpsid i");
    lp_stm32_assert_file = file;
    lp_stm32_assert_line = line;
    for (;;) {
    }
}
