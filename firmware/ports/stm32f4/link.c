/* The link to the host: USART1 on PA9 (TX) / PA10 (RX), AF7, 8N1 at LP_STM32_BAUD. Reception
 * fills a ring buffer, by DMA on the chip (by the receive interrupt under QEMU); transmission is
 * polled. Shared by the bootloader and the application.
 *
 * Why DMA: at 2 Mbaud a byte comes every 5 us, 200 000 a second. Taken by an interrupt each, that
 * was about 10 % of the CPU (bench/firmware.py measured 88 cycles per byte), and a byte was lost
 * (ORE) whenever something held the interrupt off for more than a byte time. DMA2 stream 2 channel 4
 * (USART1_RX, RM0090 10.3.3 table 43) in circular mode (10.3.9) copies each byte into the ring as
 * it arrives, and the ring's write position is LP_STM32_RX_RING - NDTR. A reader that lets the
 * DMA lap it (the main loop more than 20 ms behind the link) finds older bytes overwritten: the
 * decoder then sees CRC or framing errors, which STATS counts (lp_port.h: nothing lost silently).
 * QEMU 7.2's netduinoplus2 has no DMA controller: there the receive interrupt fills the ring.
 *
 * lp_port_link_* are USART1's, unless the program (application or bootloader) has put its links
 * (links.c: USART1 and USB) in lp_stm32_link_other, which it does while a USB host is there. USART1 cannot tell where bytes
 * were lost (an overrun is counted, and the decoder's CRC finds the damage): it never reports a
 * break. */
#include "lp_port.h"
#include "stm32f4_port.h"
#include "stm32f4_regs.h"

#ifndef LP_STM32_BAUD
#define LP_STM32_BAUD 2000000u
#endif
#ifndef LP_STM32_RX_RING
#define LP_STM32_RX_RING 4096u /* bytes, a power of two: 20 ms at 2 Mbaud */
#endif
#if (LP_STM32_RX_RING & (LP_STM32_RX_RING - 1u)) != 0 || LP_STM32_RX_RING > 65535u
#error "LP_STM32_RX_RING must be a power of two that NDTR holds (at most 65535)"
#endif

/* above the scan timer (drive.c): the receive ring must never miss a byte behind a scan step
 * that shifts a long chain */
#define PRIO_USART1 0x40u

volatile lp_stm32_link_counters lp_stm32_link;

#define RX_STREAM (&DMA2->S[2])
#define RX_CHANNEL 4u
#define RX_CONFIG (((uint32_t)RX_CHANNEL << DMA_SxCR_CHSEL_SHIFT) | DMA_SxCR_PL_HIGH | DMA_SxCR_MINC | \
                   DMA_SxCR_CIRC) /* DIR = 00: peripheral to memory; byte items */

static uint8_t rx_ring[LP_STM32_RX_RING]; /* in SRAM: DMA cannot reach the CCM (RM0090 2.3.1) */
static bool rx_by_dma;
static volatile uint32_t rx_head; /* the interrupt's write position (no DMA) */
static volatile uint32_t rx_tail; /* written by lp_stm32_usart_read only */

/* Where the next received byte goes. */
static inline __attribute__((always_inline)) uint32_t rx_write_position(void)
{
    if (rx_by_dma) {
        /* NDTR counts LP_STM32_RX_RING .. 1 and reloads after the last byte (10.3.9) */
        return (LP_STM32_RX_RING - RX_STREAM->NDTR) & (LP_STM32_RX_RING - 1u);
    }
    return rx_head;
}

/* The ring was full: USART1's interrupt is off in the NVIC and the byte waits in DR until
 * lp_stm32_usart_read has made room. Set by the interrupt, cleared by lp_stm32_usart_read, never both
 * at once: the interrupt cannot run while it is set. */
static volatile bool rx_held;
#define USART1_NVIC_BIT (1u << (IRQ_USART1 & 31u))

void lp_stm32_usart1_irq(void)
{
    /* Bounded: at most a few bytes can be pending (QEMU hands over one per DR read). */
    for (unsigned n = 0; n < 8u; n++) {
        uint32_t sr = USART1->SR;
        if (!(sr & (USART_SR_RXNE | USART_SR_ORE))) {
            break;
        }
        const uint32_t head = rx_head, next = (head + 1u) & (LP_STM32_RX_RING - 1u);
        if (next == rx_tail) {
            /* Full: the byte stays in DR instead of being dropped. QEMU's USART offers the next
             * byte only once DR is read, so the host's bytes wait in its pty and none is lost. The
             * host may have two frames in flight, more than the ring on a large layout, and under
             * TCG the main loop at times falls that far behind: dropping then cost CRC and framing
             * errors. Off in the NVIC, not by RXNEIE: QEMU 7.2 keeps the line up while RXNE is set. */
            NVIC_ICER[IRQ_USART1 >> 5] = USART1_NVIC_BIT;
            rx_held = true;
            lp_stm32_link.rx_held++;
            return;
        }
        uint8_t byte = (uint8_t)USART1->DR; /* SR then DR read also clears ORE, FE, NF */
        if (sr & USART_SR_ORE) {
            lp_stm32_link.rx_overruns++;
        }
        if (sr & (USART_SR_FE | USART_SR_NF)) {
            lp_stm32_link.rx_errors++;
        }
        rx_ring[head] = byte;
        rx_head = next;
        lp_stm32_link.rx_bytes++;
    }
}

/* The ring's bytes: lp_stm32_usart_read's, and lp_port_link_read's own copy (the idle main loop
 * comes through here at every scan slot: no call more than the UART-only port made). */
static inline __attribute__((always_inline)) size_t ring_read(uint8_t *buf, size_t max)
{
    size_t n = 0;
    uint32_t tail = rx_tail;
    const uint32_t head = rx_write_position();
    if (tail == head) {
        return 0; /* the idle loop's case: nothing came */
    }
    while (n < max && tail != head) {
        buf[n++] = rx_ring[tail];
        tail = (tail + 1u) & (LP_STM32_RX_RING - 1u);
    }
    rx_tail = tail;
    if (rx_held && n != 0u) {
        rx_held = false;
        NVIC_ISER[IRQ_USART1 >> 5] = USART1_NVIC_BIT; /* still pending: the held byte comes now */
    }
    if (rx_by_dma) {
        lp_stm32_link.rx_bytes += n; /* the interrupt counts its own */
    }
    return n;
}

size_t lp_stm32_usart_read(uint8_t *buf, size_t max) { return ring_read(buf, max); }

/* ---- the port's link (lp_port.h): USART1, or the links (links.c) while USB is in use */

const lp_stm32_link_ops *lp_stm32_link_other;

size_t lp_port_link_read(uint8_t *buf, size_t max)
{
    const lp_stm32_link_ops *other = lp_stm32_link_other;
    return other != NULL ? other->read(buf, max) : ring_read(buf, max);
}

bool lp_port_link_take_break(void)
{
    const lp_stm32_link_ops *other = lp_stm32_link_other;
    return other != NULL && other->take_break(); /* USART1 never knows where bytes were lost */
}

size_t lp_port_link_write(const uint8_t *buf, size_t len)
{
    const lp_stm32_link_ops *other = lp_stm32_link_other;
    return other != NULL ? other->write(buf, len) : lp_stm32_usart_write(buf, len);
}

bool lp_stm32_link_rx_pending(void)
{
    return rx_write_position() != rx_tail;
}

size_t lp_stm32_usart_write(const uint8_t *buf, size_t len)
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
    const lp_stm32_link_ops *other = lp_stm32_link_other;
    if (other != NULL && other->drain != NULL) {
        other->drain();
    }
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
    rx_by_dma = !lp_stm32_emulated();
    uint32_t cr1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | (rx_by_dma ? 0u : USART_CR1_RXNEIE);
    if (pclk / 16u >= baud) {
        USART1->BRR = (pclk + baud / 2u) / baud; /* 16x oversampling: BRR = USARTDIV * 16 */
    } else {
        uint32_t x8 = (2u * pclk + baud) / (2u * baud); /* 8x oversampling: USARTDIV * 8 */
        USART1->BRR = ((x8 & ~7u) << 1) | (x8 & 7u);
        cr1 |= USART_CR1_OVER8;
    }
    USART1->CR2 = 0;
    USART1->CR3 = 0;
    rx_tail = rx_head = 0;
    if (rx_by_dma) {
        RCC->AHB1ENR |= RCC_AHB1ENR_DMA2;
        (void)RCC->AHB1ENR; /* the clock is on two cycles after the write (errata 2.1.13) */
        RX_STREAM->CR = 0;
        for (unsigned passes = 0; passes < 100000u && (RX_STREAM->CR & DMA_SxCR_EN); passes++) {
        } /* 10.3.17: reconfigure only once EN reads 0 */
        DMA2->LIFCR = DMA_LIFCR_ALL2; /* 10.5.5: the stream's flags clear before EN is set */
        RX_STREAM->PAR = (uint32_t)(uintptr_t)&USART1->DR;
        RX_STREAM->M0AR = (uint32_t)(uintptr_t)rx_ring;
        RX_STREAM->NDTR = LP_STM32_RX_RING;
        RX_STREAM->FCR = 0; /* direct mode */
        RX_STREAM->CR = RX_CONFIG | DMA_SxCR_EN;
        USART1->CR3 = USART_CR3_DMAR; /* each received byte requests the stream (30.6.6) */
    }
    USART1->CR1 = cr1;
    if (!rx_by_dma) {
        nvic_enable(IRQ_USART1, PRIO_USART1);
    }
}
