/* USART1 at 0x40011000, IRQ 37 (RM0090 Rev 21 section 30; registers 30.6), on APB2.
 *
 * Timing: a bit lasts 8 x (2 - OVER8) x USARTDIV PCLK2 cycles (30.3.4), which is BRR cycles with
 * OVER8 = 0 and 8 x mantissa + fraction[2:0] cycles with OVER8 = 1 (30.6.3); a frame is start bit,
 * 8 or 9 data bits (M) and the STOP bits of CR2.
 *
 * Transmit (30.3.2): with UE and TE, a DR write goes to the shift register at once when it is
 * empty (TXE set again), else when the shift register frees; each frame goes to the facade's
 * `tx_sink(byte, t_ps)` at its end (the end of the stop bit; buffered here, s.tx_full when the
 * buffer is full). TC is set when a data frame ends with TDR empty and cleared by the next DR write.
 * Setting TE sends an idle frame first ("Setting the TE bit drives the USART to send an idle frame
 * as first transmission").
 *
 * Receive (30.3.3): `offer(data)` puts bytes on the RX line; with UE and RE they arrive one frame
 * apart, the first one frame after it was offered (or after the previous byte). A byte that arrives
 * while RXNE is set is lost and sets ORE; RXNE clears on a DR read, ORE (and NF, FE, PE) on a read of
 * SR followed by a read of DR (30.6.1). Bytes that reach a disabled receiver are lost (`rx_lost`).
 * The queue of offered bytes is a ring of LP_USART_RX_RING bytes here; the facade keeps what does
 * not fit and pushes it in as room frees (s.rx_low when the ring runs dry with bytes outside).
 *
 * DMA (30.3.13): with CR3.DMAR a received byte requests the DMA stream attached to USART1_RX (set
 * by the DMA2 model, native_dma.c, while such a stream runs: lp_usart_dma_attached), which reads DR
 * at once: the byte goes to the stream (lp_dma_rx), RXNE is cleared again, so no overrun can occur
 * while the stream keeps up.
 *
 * The interrupt line (30.4, table 147) is TXE.TXEIE | TC.TCIE | (RXNE or ORE).RXNEIE | IDLE.IDLEIE |
 * PE.PEIE. Not modelled: parity, noise and framing errors (the line is clean), IDLE, LIN, smartcard,
 * IrDA, hardware flow control, transmit DMA (DMAT).
 *
 * This was latpanel/emu/stm32f4/usart.py (now its facade): every received byte, one per 5 us of
 * emulated time at 2 Mbaud, made the C models hand over to Python. */
#include <string.h>

#include "native.h"

#define SR_PE 1u
#define SR_FE 2u
#define SR_NF 4u
#define SR_ORE 8u
#define SR_IDLE 16u
#define SR_RXNE 32u
#define SR_TC 64u
#define SR_TXE 128u
#define SR_RC_W0 (SR_RXNE | SR_TC | (1u << 8) | (1u << 9)) /* RXNE, TC, LBD, CTS: cleared by writing 0 */
#define SR_ERRORS (SR_PE | SR_FE | SR_NF | SR_ORE | SR_IDLE)
#define CR1_RE 4u
#define CR1_TE 8u
#define CR1_IDLEIE 16u
#define CR1_RXNEIE 32u
#define CR1_TCIE 64u
#define CR1_TXEIE 128u
#define CR1_PEIE 256u
#define CR1_M (1u << 12)
#define CR1_UE (1u << 13)
#define CR1_OVER8 (1u << 15)
#define CR3_DMAR (1u << 6)
#define IRQ_NUMBER 37

static const uint32_t STOP_HALF_BITS[4] = {2, 1, 4, 3}; /* CR2 STOP: 1, 0.5, 2, 1.5 stop bits */

typedef unsigned __int128 u128;

void lp_native_schedule(lp_native *n); /* native_bus.c */

/* ---- timing */

/* One frame on the wire at the programmed baud rate, 0 without a divider (or without a clock). */
static uint64_t frame_ps(lp_native *n)
{
    const lp_usart *u = &n->usart1;
    uint64_t div = u->cr1 & CR1_OVER8 ? ((u->brr >> 4) << 3) | (u->brr & 7u) : u->brr & 0xFFFFu;
    uint64_t hz = n->s.pclk2_hz;
    if (div == 0 || hz == 0) {
        return 0;
    }
    uint64_t half_bits = 2u * (1u + (u->cr1 & CR1_M ? 9u : 8u)) + STOP_HALF_BITS[(u->cr2 >> 12) & 3u];
    u128 num = (u128)div * half_bits * PS_PER_S, den = (u128)2u * hz;
    return (uint64_t)((num + den - 1u) / den);
}

static int on(const lp_usart *u, uint32_t bit) { return (u->cr1 & CR1_UE) && (u->cr1 & bit); }

static void update_irq(lp_native *n)
{
    const lp_usart *u = &n->usart1;
    uint32_t sr = u->sr, cr1 = u->cr1;
    lp_irq(n, IRQ_NUMBER, ((sr & SR_TXE) && (cr1 & CR1_TXEIE)) || ((sr & SR_TC) && (cr1 & CR1_TCIE)) ||
                              ((sr & (SR_RXNE | SR_ORE)) && (cr1 & CR1_RXNEIE)) ||
                              ((sr & SR_IDLE) && (cr1 & CR1_IDLEIE)) || ((sr & SR_PE) && (cr1 & CR1_PEIE)));
}

static void tx_start(lp_native *n, uint64_t t, int idle, uint32_t data)
{
    uint64_t frame = frame_ps(n);
    if (frame) {
        lp_usart *u = &n->usart1;
        u->shift_idle = (uint32_t)idle;
        u->shift = data;
        u->shift_end = t + frame;
    }
}

/* TDR into the shift register when it is free. */
static void tx_take(lp_native *n, uint64_t t)
{
    lp_usart *u = &n->usart1;
    if (u->shift_end == LP_NEVER && u->tdr_full && on(u, CR1_TE) && frame_ps(n)) {
        u->tdr_full = 0;
        u->sr |= SR_TXE;
        tx_start(n, t, 0, u->tdr);
    }
}

static void tx_out(lp_native *n, uint32_t data, uint64_t t)
{
    lp_usart *u = &n->usart1;
    if (u->tx_count == LP_USART_TX_ENTRIES && n->s.tx_full != NULL) {
        n->s.tx_full(); /* the facade drains into its tx_sink */
    }
    if (u->tx_count == LP_USART_TX_ENTRIES) {
        u->tx_lost++;
        return;
    }
    u->tx_byte[u->tx_count] = (uint16_t)data;
    u->tx_t[u->tx_count] = t;
    u->tx_count++;
}

static int dma_takes(const lp_usart *u) { return (u->cr3 & CR3_DMAR) && u->dma_stream >= 0; }

static void arrive(lp_native *n, uint32_t byte, uint64_t t)
{
    (void)t; /* the DMA takes it at once: it is in memory from now on (native_dma.c) */
    lp_usart *u = &n->usart1;
    if (!on(u, CR1_RE)) {
        u->rx_lost++;
    } else if (dma_takes(u) && !(u->sr & SR_RXNE) && lp_dma_rx(n, u->dma_stream, byte)) {
        u->rdr = byte; /* RXNE set, and cleared by the DMA's read of DR at once */
    } else if (u->sr & SR_RXNE) {
        u->sr |= SR_ORE; /* RDR keeps the previous byte, this one is lost (30.3.3) */
    } else {
        u->rdr = byte;
        u->sr |= SR_RXNE;
    }
}

static uint64_t queued(const lp_usart *u) { return u->rx_count + u->rx_outside; }

static void drop_queue(lp_usart *u)
{
    u->rx_lost += queued(u);
    u->rx_head = u->rx_count = 0;
    if (u->rx_outside) {
        u->rx_outside = 0;
        u->rx_drops++;
    }
}

/* The first queued byte, from the facade's overflow when the ring ran dry; -1 if none came. */
static int pop(lp_native *n)
{
    lp_usart *u = &n->usart1;
    if (u->rx_count == 0 && u->rx_outside && n->s.rx_low != NULL) {
        n->s.rx_low(); /* the facade pushes (lp_usart_push) */
    }
    if (u->rx_count == 0) {
        return -1;
    }
    uint8_t byte = u->rx[u->rx_head];
    u->rx_head = (u->rx_head + 1u) % LP_USART_RX_RING;
    u->rx_count--;
    return byte;
}

/* ---- the model's interface (native.h) */

void lp_usart_reset(lp_native *n)
{
    lp_usart *u = &n->usart1;
    u->sr = SR_TXE | SR_TC; /* 0x00C0 */
    u->brr = u->cr1 = u->cr2 = u->cr3 = u->gtpr = 0;
    u->rdr = 0;
    u->tdr = u->tdr_full = 0;
    u->shift = 0;
    u->shift_idle = 1;
    u->shift_end = LP_NEVER;
    u->rx_head = u->rx_count = 0;
    if (u->rx_outside) {
        u->rx_outside = 0;
        u->rx_drops++;
    }
    u->rx_next = LP_NEVER;
    u->rx_line_free = 0;
    u->sr_seen = 0;
    u->rx_lost = 0;
    lp_irq(n, IRQ_NUMBER, 0);
}

void lp_usart_advance(lp_native *n, uint64_t now)
{
    lp_usart *u = &n->usart1;
    if (!u->present) { /* a machine without a USART1: its state is not even reset */
        return;
    }
    while (u->shift_end != LP_NEVER && u->shift_end <= now) {
        uint64_t t = u->shift_end;
        int idle = (int)u->shift_idle;
        uint32_t data = u->shift;
        u->shift_end = LP_NEVER;
        if (!idle) {
            tx_out(n, data, t);
        }
        tx_take(n, t);
        if (u->shift_end == LP_NEVER && !u->tdr_full && !idle) {
            u->sr |= SR_TC;
        }
    }
    while (u->rx_next != LP_NEVER && u->rx_next <= now) {
        uint64_t t = u->rx_line_free = u->rx_next;
        int byte = pop(n);
        if (byte < 0) {
            lp_fault(n, "USART1: the facade did not refill the receive queue (a model's bug)");
            drop_queue(u);
            u->rx_next = LP_NEVER;
            break;
        }
        arrive(n, (uint32_t)byte, t);
        uint64_t frame = frame_ps(n);
        u->rx_next = queued(u) && frame ? t + frame : LP_NEVER;
        if (u->rx_next == LP_NEVER) {
            drop_queue(u);
        }
    }
    update_irq(n);
}

uint64_t lp_usart_next_change(lp_native *n)
{
    const lp_usart *u = &n->usart1;
    if (!u->present) {
        return LP_NEVER;
    }
    return u->shift_end < u->rx_next ? u->shift_end : u->rx_next;
}

/* A frame that may raise an interrupt: a sent one with TXEIE or TCIE, a received one with RXNEIE
 * or a DMA stream's interrupt enabled. A byte the DMA takes quietly, or one sent with no
 * interrupt, is only a change (delivered before the CPU's next access). */
uint64_t lp_usart_next_event(lp_native *n)
{
    const lp_usart *u = &n->usart1;
    uint64_t t = LP_NEVER;
    if (!u->present) {
        return LP_NEVER;
    }
    if (u->shift_end != LP_NEVER && (u->cr1 & (CR1_TXEIE | CR1_TCIE))) {
        t = u->shift_end;
    }
    if (u->rx_next != LP_NEVER && u->rx_next < t &&
        ((u->cr1 & CR1_RXNEIE) || (dma_takes(u) && lp_dma_rx_interrupts(n, u->dma_stream)))) {
        t = u->rx_next;
    }
    return t;
}

uint32_t lp_usart_read(lp_native *n, uint32_t offset, uint32_t size)
{
    lp_usart *u = &n->usart1;
    uint32_t reg = offset & ~3u, word;
    switch (reg) {
    case 0x00:
        u->sr_seen = u->sr & SR_ERRORS;
        word = u->sr;
        break;
    case 0x04:
        word = u->rdr;
        u->sr &= ~(SR_RXNE | u->sr_seen);
        u->sr_seen = 0;
        update_irq(n);
        break;
    case 0x08: word = u->brr; break;
    case 0x0C: word = u->cr1; break;
    case 0x10: word = u->cr2; break;
    case 0x14: word = u->cr3; break;
    case 0x18: word = u->gtpr; break;
    default: word = 0; break;
    }
    return lp_lane(word, offset, size);
}

void lp_usart_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value)
{
    lp_usart *u = &n->usart1;
    uint64_t now = lp_now(n);
    uint32_t reg = offset & ~3u;
    switch (reg) {
    case 0x00:
        u->sr &= lp_merge_write(u->sr, offset, size, value) | ~SR_RC_W0;
        break;
    case 0x04:
        u->tdr = lp_merge_write(0, offset, size, value) & 0x1FFu;
        u->tdr_full = 1;
        u->sr &= ~(SR_TXE | SR_TC);
        break;
    case 0x08: u->brr = lp_merge_write(u->brr, offset, size, value) & 0xFFFFu; break;
    case 0x0C: {
        int was_sending = on(u, CR1_TE);
        u->cr1 = lp_merge_write(u->cr1, offset, size, value) & 0xBFFFu;
        if (on(u, CR1_TE) && !was_sending && u->shift_end == LP_NEVER) {
            tx_start(n, now, 1, 0);
        }
        break;
    }
    case 0x10: u->cr2 = lp_merge_write(u->cr2, offset, size, value) & 0x7F7Fu; break;
    case 0x14: u->cr3 = lp_merge_write(u->cr3, offset, size, value) & 0x0FFFu; break;
    case 0x18: u->gtpr = lp_merge_write(u->gtpr, offset, size, value) & 0xFFFFu; break;
    default: break;
    }
    tx_take(n, now);
    update_irq(n);
}

/* ---- DMA2's USART1_RX streams (native_dma.c) */

void lp_usart_dma_attached(lp_native *n, int stream)
{
    lp_usart *u = &n->usart1;
    u->dma_stream = stream;
    if (dma_takes(u) && (u->sr & SR_RXNE) && lp_dma_rx(n, stream, u->rdr)) {
        u->sr &= ~SR_RXNE;
        update_irq(n);
    }
}

void lp_usart_dma_detached(lp_native *n, int stream)
{
    (void)stream; /* as the Python model had it: one stream at a time, the last one started */
    n->usart1.dma_stream = -1;
}

/* ---- the facade's calls (latpanel/emu/stm32f4/usart.py) */

void lp_usart_connect(lp_native *n)
{
    if (!n->usart1.present) {
        n->usart1.present = 1;
        n->usart1.dma_stream = -1;
    }
}

int lp_usart_offer(lp_native *n, uint64_t count)
{
    lp_usart *u = &n->usart1;
    uint64_t now = lp_now(n);
    lp_usart_advance(n, now);
    uint64_t frame = frame_ps(n);
    int taken = on(u, CR1_RE) && frame;
    if (!taken) {
        u->rx_lost += count;
    } else {
        u->rx_outside += count;
        if (u->rx_next == LP_NEVER && queued(u)) {
            u->rx_next = (now > u->rx_line_free ? now : u->rx_line_free) + frame;
        }
    }
    lp_native_schedule(n);
    return taken;
}

uint32_t lp_usart_push(lp_native *n, const uint8_t *data, uint32_t count)
{
    lp_usart *u = &n->usart1;
    uint64_t room = LP_USART_RX_RING - u->rx_count;
    uint32_t k = (uint32_t)(count < room ? count : room);
    if (k > u->rx_outside) {
        k = (uint32_t)u->rx_outside;
    }
    uint32_t at = (u->rx_head + u->rx_count) % LP_USART_RX_RING;
    uint32_t first = k < LP_USART_RX_RING - at ? k : LP_USART_RX_RING - at;
    memcpy(&u->rx[at], data, first);
    memcpy(&u->rx[0], data + first, k - first);
    u->rx_count += k;
    u->rx_outside -= k;
    return k;
}

uint64_t lp_usart_backlog(lp_native *n) { return queued(&n->usart1); }
uint64_t lp_usart_rx_lost(lp_native *n) { return n->usart1.rx_lost; }
uint64_t lp_usart_rx_drops(lp_native *n) { return n->usart1.rx_drops; }

uint32_t lp_usart_tx_drain(lp_native *n, uint16_t *bytes, uint64_t *t_ps, uint32_t max)
{
    lp_usart *u = &n->usart1;
    uint32_t k = u->tx_count < max ? u->tx_count : max;
    memcpy(bytes, u->tx_byte, k * sizeof *bytes);
    memcpy(t_ps, u->tx_t, k * sizeof *t_ps);
    memmove(u->tx_byte, u->tx_byte + k, (u->tx_count - k) * sizeof *bytes);
    memmove(u->tx_t, u->tx_t + k, (u->tx_count - k) * sizeof *t_ps);
    u->tx_count -= k;
    return k;
}
