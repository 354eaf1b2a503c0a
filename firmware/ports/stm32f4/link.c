/* The link to the host: USART1 on PA9 (TX) / PA10 (RX), AF7, 8N1 at LP_STM32_BAUD. Reception
 * fills a ring buffer from the receive interrupt; transmission is polled. Shared by the bootloader
 * and the application. */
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

/* above the scan timer (drive.c): the receive ring must never miss a byte behind a scan step
 * that shifts a long chain */
#define PRIO_USART1 0x40u

volatile lp_stm32_link_counters lp_stm32_link;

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

void lp_stm32_link_drain(void)
{
    if (!(RCC->APB2ENR & RCC_APB2ENR_USART1) || !(USART1->CR1 & USART_CR1_UE)) {
        return; /* never set up: nothing queued */
    }
    /* TC: the shift register is empty too. Two byte times at the slowest baud we set; counted in
     * loop passes, not micros, so a reset works even with a dead timer. */
    for (uint32_t passes = 0; passes < 200000u; passes++) {
        if (USART1->SR & USART_SR_TC) {
            return;
        }
    }
    lp_stm32_link.tx_timeouts++;
}

void lp_stm32_link_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOA;
    RCC->APB2ENR |= RCC_APB2ENR_USART1;
    (void)RCC->APB2ENR; /* the clock is on two cycles after the write (errata 2.1.13) */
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
