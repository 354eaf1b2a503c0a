/* SPI1 at 0x40013000, IRQ 35, on APB2 (RM0090 Rev 21 section 28; registers 28.5), master mode.
 *
 * A DR write fills the TX buffer (TXE clear); with SPE and MSTR the buffer moves into the shift
 * register as soon as that is free (TXE set again) and its 8 (DFF = 0) or 16 bits leave MOSI at
 * f_PCLK2 / 2^(BR+1) per bit (28.5.1), LSB first with LSBFIRST. A frame written while the previous
 * one shifts follows it without a gap; BSY stays set from the first bit to the end of the last
 * (28.3.7). Each frame goes to the pin trace (lp_trace_shift) when its last bit is out; t0 and the
 * frame ends are exact to the picosecond on the PCLK2 grid of the burst, ps_per_bit is rounded to
 * the nearest picosecond.
 *
 * In full duplex (BIDIMODE = 0, RXONLY = 0) every frame also receives one from MISO, which nothing
 * drives here (reads 0): RXNE, and OVR when RXNE was still set (the new frame is lost; OVR clears on
 * a DR read followed by an SR read). BIDIMODE with BIDIOE = 1 is transmit-only: nothing received.
 * A master whose software NSS is low (SSM = 1, SSI = 0) gets a mode fault (28.3.10: MODF, SPE and
 * MSTR cleared; MODF clears on an SR read followed by a CR1 write).
 *
 * DMA (28.3.9): with TXDMAEN the transmit buffer requests a byte whenever TXE is set, and a DMA2
 * stream (native_dma.c) answers at once. So when a stream starts, the whole burst is known: byte 0
 * is written at the start, byte 1 when byte 0 moves into the shift register, byte k when byte k - 1
 * does (k >= 2), and the bytes leave MOSI back to back. lp_spi_dma_start returns that schedule
 * (lp_spi_burst: the byte ends are computed, not stored); SR's TXE and BSY are read off it, and the
 * burst goes to the trace as one transfer when its last bit is out (t0 its first bit, ps_per_bit
 * rounded down, so no modelled edge comes after the true one). The time between a request and the
 * DMA's write (a few AHB cycles, 10.3.5) is taken as zero: the byte time the TX buffer gives it
 * hides it. Not modelled: slave mode, receive-only and bidirectional receive, CRC, TI frame format,
 * I2S, RX DMA, a CPU write into DR during a DMA burst (a fault). */
#include <string.h>

#include "native.h"

#define CR1_MSTR (1u << 2)
#define CR1_SPE (1u << 6)
#define CR1_LSBFIRST (1u << 7)
#define CR1_SSI (1u << 8)
#define CR1_SSM (1u << 9)
#define CR1_RXONLY (1u << 10)
#define CR1_DFF (1u << 11)
#define CR1_BIDIMODE (1u << 15)
#define CR2_TXDMAEN (1u << 1)
#define CR2_ERRIE (1u << 5)
#define CR2_RXNEIE (1u << 6)
#define CR2_TXEIE (1u << 7)
#define SR_RXNE 1u
#define SR_TXE 2u
#define SR_CRCERR (1u << 4)
#define SR_MODF (1u << 5)
#define SR_OVR (1u << 6)
#define SR_BSY (1u << 7)
#define SPI1_IRQ 35

typedef unsigned __int128 u128;

/* ceil(a * PS_PER_S / hz), a * 1e12 being past 64 bits for long bursts */
static uint64_t cycles_to_ps(uint64_t cycles, uint64_t hz)
{
    return (uint64_t)(((u128)cycles * PS_PER_S + hz - 1u) / hz);
}

/* ---- the DMA burst's schedule */

uint64_t lp_spi_burst_end(const lp_spi_burst *b, uint32_t k)
{
    return b->start + cycles_to_ps((uint64_t)(k + 1u) * b->cycles_per_byte, b->hz);
}

uint64_t lp_spi_burst_written_at(const lp_spi_burst *b, uint32_t k)
{
    return k == 0 ? b->requested : k == 1 ? b->start : lp_spi_burst_end(b, k - 2u);
}

uint32_t lp_spi_burst_written(const lp_spi_burst *b, uint64_t t)
{
    /* 2 + the byte ends among the first count - 2 at or before t: end(k) <= t exactly when
     * (k + 1) * cycles * 1e12 <= (t - start) * hz (a ceiling is <= an integer when its argument is) */
    if (t < b->start || b->count == 1)
        return 1;
    u128 q = (u128)(t - b->start) * b->hz / ((u128)b->cycles_per_byte * PS_PER_S);
    return 2u + (q < b->count - 2u ? (uint32_t)q : b->count - 2u);
}

static uint64_t burst_tx_empty_from(const lp_spi_burst *b) /* the last byte in the shift register */
{
    return b->count == 1 ? b->start : lp_spi_burst_end(b, b->count - 2u);
}

static uint64_t burst_last_end(const lp_spi_burst *b) { return lp_spi_burst_end(b, b->count - 1u); }

/* ---- state */

static int running(const lp_spi *s) { return (s->cr1 & CR1_SPE) && (s->cr1 & CR1_MSTR); }
static int full_duplex(const lp_spi *s) { return !(s->cr1 & (CR1_BIDIMODE | CR1_RXONLY)); }

static uint32_t sr(const lp_spi *s, uint64_t now)
{
    int txe = !s->has_txbuf, bsy = s->has_frame;
    if (s->has_dma) {
        const lp_spi_burst *d = &s->dma;
        txe = txe && !(d->requested <= now && now < burst_tx_empty_from(d));
        bsy = bsy || (d->start <= now && now < burst_last_end(d));
    }
    return s->flags | (txe ? SR_TXE : 0u) | (bsy ? SR_BSY : 0u);
}

static void update_irq(lp_native *n, uint64_t now)
{
    const lp_spi *s = &n->spi1;
    uint32_t r = sr(s, now), cr2 = s->cr2;
    lp_irq(n, SPI1_IRQ, ((r & SR_TXE) && (cr2 & CR2_TXEIE)) || ((r & SR_RXNE) && (cr2 & CR2_RXNEIE)) ||
                            ((r & (SR_OVR | SR_MODF | SR_CRCERR)) && (cr2 & CR2_ERRIE)));
}

void lp_spi_reset(lp_native *n)
{
    lp_spi *s = &n->spi1;
    s->cr1 = s->cr2 = s->flags = 0;
    s->crcpr = 7, s->i2scfgr = 0, s->i2spr = 2;
    s->has_txbuf = s->has_frame = s->has_burst = s->has_dma = 0;
    s->txbuf = s->rdr = 0;
    s->dr_read = s->modf_seen = 0;
    lp_irq(n, SPI1_IRQ, 0);
}

/* TX buffer into the shift register, continuing the burst when the last frame ends at t. */
static void take(lp_native *n, uint64_t t)
{
    lp_spi *s = &n->spi1;
    if (s->has_frame || !s->has_txbuf || !running(s))
        return;
    uint64_t hz = n->s.pclk2_hz;
    if (hz == 0) {
        lp_fault(n, "SPI1: PCLK2 is not running");
        return;
    }
    uint64_t cycles_per_bit = 2u << ((s->cr1 >> 3) & 7u);
    uint32_t nbits = s->cr1 & CR1_DFF ? 16u : 8u;
    if (!s->has_burst || s->burst_hz != hz || s->burst_start + cycles_to_ps(s->burst_cycles, hz) != t) {
        s->has_burst = 1;
        s->burst_start = t, s->burst_hz = hz, s->burst_cycles = 0;
    }
    s->burst_cycles += nbits * cycles_per_bit;
    s->has_frame = 1;
    s->frame_value = s->txbuf, s->frame_nbits = nbits, s->frame_t0 = t;
    s->frame_end = s->burst_start + cycles_to_ps(s->burst_cycles, hz);
    s->frame_ps_per_bit = (cycles_per_bit * PS_PER_S + hz / 2u) / hz;
    s->has_txbuf = 0;
}

/* ---- DMA (native_dma.c calls these) */

int lp_spi_dma_start(lp_native *n, const uint8_t *data, uint32_t count, uint64_t now, lp_spi_burst *out)
{
    lp_spi *s = &n->spi1;
    if (!(s->cr2 & CR2_TXDMAEN) || !running(s)) {
        lp_fault(n, "SPI1: a DMA stream started while SPI1 asks for no transmit DMA (TXDMAEN, SPE, "
                    "MSTR): a stream waiting for requests is not modelled");
        return 0;
    }
    if (s->has_txbuf || s->has_dma) {
        lp_fault(n, "SPI1: a DMA burst into a full TX buffer is not modelled");
        return 0;
    }
    uint64_t hz = n->s.pclk2_hz;
    if (hz == 0 || count == 0 || count >= LP_BURST_BYTES) {
        lp_fault(n, "SPI1: a DMA burst without PCLK2, or of no or too many bytes");
        return 0;
    }
    uint64_t nbits = s->cr1 & CR1_DFF ? 16u : 8u;
    lp_spi_burst *d = &s->dma;
    d->requested = now;
    d->start = s->has_frame ? s->frame_end : now;
    d->cycles_per_byte = nbits * (2u << ((s->cr1 >> 3) & 7u));
    d->hz = hz;
    d->count = count;
    s->dma_ps_per_bit = d->cycles_per_byte * PS_PER_S / (hz * nbits);
    memcpy(s->dma_data, data, count);
    s->has_dma = 1;
    *out = *d;
    return 1;
}

void lp_spi_dma_truncate(lp_native *n, uint32_t count)
{
    lp_spi *s = &n->spi1;
    if (s->has_dma && count < s->dma.count)
        s->dma.count = count;
}

static void dma_finish(lp_native *n)
{
    lp_spi *s = &n->spi1;
    s->has_dma = 0;
    lp_trace_shift(n, s->dma_data, s->dma.count, (s->cr1 & CR1_LSBFIRST) != 0, s->dma.start, s->dma_ps_per_bit);
    if (full_duplex(s)) { /* a byte came in per byte out */
        if ((s->flags & SR_RXNE) || s->dma.count > 1)
            s->flags |= SR_OVR;
        s->flags |= SR_RXNE;
        s->rdr = 0;
    }
}

/* ---- time */

void lp_spi_advance(lp_native *n, uint64_t t_ps)
{
    lp_spi *s = &n->spi1;
    while (s->has_frame && s->frame_end <= t_ps) {
        uint32_t v = s->frame_value, nbits = s->frame_nbits;
        int lsb_first = (s->cr1 & CR1_LSBFIRST) != 0;
        uint8_t bytes[2];
        s->has_frame = 0;
        if (nbits == 16) { /* packed in the order the bits leave MOSI */
            bytes[0] = (uint8_t)(lsb_first ? v : v >> 8);
            bytes[1] = (uint8_t)(lsb_first ? v >> 8 : v);
        } else {
            bytes[0] = (uint8_t)v;
        }
        lp_trace_shift(n, bytes, nbits / 8u, lsb_first, s->frame_t0, s->frame_ps_per_bit);
        if (full_duplex(s)) { /* a frame came in on MISO */
            if (s->flags & SR_RXNE) {
                s->flags |= SR_OVR;
            } else {
                s->rdr = 0;
                s->flags |= SR_RXNE;
            }
        }
        take(n, s->frame_end);
    }
    if (s->has_dma && burst_last_end(&s->dma) <= t_ps)
        dma_finish(n);
    update_irq(n, t_ps);
}

uint64_t lp_spi_frame_end(lp_native *n)
{
    const lp_spi *s = &n->spi1;
    if (s->has_frame)
        return s->frame_end;
    return s->has_dma ? burst_last_end(&s->dma) : LP_NEVER;
}

/* The end of the frame being shifted or of the DMA burst: the bits reach the pin trace then. */
uint64_t lp_spi_next_change(lp_native *n)
{
    const lp_spi *s = &n->spi1;
    uint64_t t = s->has_frame ? s->frame_end : LP_NEVER;
    if (s->has_dma && burst_last_end(&s->dma) < t)
        t = burst_last_end(&s->dma);
    return t;
}

/* Only when an interrupt could follow from a frame end. Without one enabled nothing outside sees
 * it until the CPU reads SR or DR, and advance catches up then (the port polls TXE and BSY). */
uint64_t lp_spi_next_event(lp_native *n)
{
    return n->spi1.cr2 & (CR2_TXEIE | CR2_RXNEIE | CR2_ERRIE) ? lp_spi_next_change(n) : LP_NEVER;
}

/* ---- registers */

uint32_t lp_spi_read(lp_native *n, uint32_t offset, uint32_t size)
{
    lp_spi *s = &n->spi1;
    uint64_t now = lp_now(n);
    uint32_t word;
    switch (offset & ~3u) {
    case 0x00: word = s->cr1; break;
    case 0x04: word = s->cr2; break;
    case 0x08: /* an SR read completes OVR's clearing sequence and starts MODF's */
        word = sr(s, now);
        if (s->dr_read)
            s->flags &= ~SR_OVR;
        s->dr_read = 0;
        s->modf_seen = (word & SR_MODF) != 0;
        break;
    case 0x0C:
        word = s->rdr;
        s->flags &= ~SR_RXNE;
        s->dr_read = 1;
        break;
    case 0x10: word = s->crcpr; break;
    case 0x1C: word = s->i2scfgr; break;
    case 0x20: word = s->i2spr; break;
    default: word = 0; break; /* RXCRCR, TXCRCR (CRC not modelled), reserved */
    }
    update_irq(n, now);
    return lp_lane(word, offset, size);
}

void lp_spi_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value)
{
    lp_spi *s = &n->spi1;
    uint64_t now = lp_now(n);
    switch (offset & ~3u) {
    case 0x00:
        s->cr1 = lp_merge_write(s->cr1, offset, size, value) & 0xFFFFu;
        if (s->modf_seen) {
            s->flags &= ~SR_MODF;
            s->modf_seen = 0;
        }
        if ((s->cr1 & CR1_MSTR) && (s->cr1 & CR1_SSM) && !(s->cr1 & CR1_SSI)) { /* 28.3.10 */
            s->flags |= SR_MODF;
            s->cr1 &= ~(CR1_SPE | CR1_MSTR);
        }
        break;
    case 0x04: s->cr2 = lp_merge_write(s->cr2, offset, size, value) & 0xF7u; break;
    case 0x08: s->flags &= lp_merge_write(sr(s, now), offset, size, value) | ~SR_CRCERR; break; /* rc_w0 */
    case 0x0C:
        if (s->has_dma) {
            lp_fault(n, "SPI1: a CPU write into DR during a DMA burst is not modelled");
            return;
        }
        s->txbuf = lp_merge_write(0, offset, size, value) & (s->cr1 & CR1_DFF ? 0xFFFFu : 0xFFu);
        s->has_txbuf = 1;
        break;
    case 0x10: s->crcpr = lp_merge_write(s->crcpr, offset, size, value) & 0xFFFFu; break;
    case 0x1C: s->i2scfgr = lp_merge_write(s->i2scfgr, offset, size, value) & 0x0FBFu; break;
    case 0x20: s->i2spr = lp_merge_write(s->i2spr, offset, size, value) & 0x03FFu; break;
    default: break;
    }
    take(n, now);
    update_irq(n, now);
}
