/* DMA2 at 0x40026400 (RM0090 Rev 21 section 10; registers 10.5): the streams that feed SPI1's
 * transmit buffer, stream 3 or 5 on channel 3, memory to peripheral; and the streams that empty
 * USART1's receive buffer, stream 2 or 5 on channel 4, peripheral to memory (table 43, DMA2 request
 * mapping).
 *
 * Registers: LISR/HISR the flags of streams 0-3 / 4-7 (FEIF, DMEIF, TEIF, HTIF, TCIF at bit 0, 6,
 * 16, 22 of the word plus 0, 2, 3, 4, 5), LIFCR/HIFCR write 1 to clear them (10.5.1-10.5.4); per
 * stream at 0x10 + 0x18 * x: SxCR, SxNDTR, SxPAR, SxM0AR, SxM1AR, SxFCR (10.5.5-10.5.10). Setting
 * EN starts the transfer of NDTR items; the hardware clears EN at its end (TCIF set, 10.3.17 "end
 * of transfer"), HTIF once half the items have gone (10.3.11). EN cleared by software during a
 * transfer stops it after the item in flight, and TCIF is set then too (10.3.17). An access to
 * memory the DMA cannot reach (the CCM, 2.3.1: only the CPU's D-bus sees it) is a bus error: TEIF,
 * EN cleared.
 *
 * When the requests come is SPI1's business: the DMA writes a byte into SPI1_DR whenever TXE is set
 * (28.3.9), so the SPI model (native_spi.c) computes the whole burst's schedule when the stream
 * starts and this model reads NDTR and the flags off that schedule. The bytes are read from memory
 * (the machine's SRAM and flash arrays) when the stream starts (the firmware does not change a
 * buffer while it is on its way out).
 *
 * USART1_RX: every byte USART1 receives with DMAR set is a request, answered at once (native_usart.c
 * calls lp_dma_rx while the stream is attached, lp_usart_dma_attached): the byte is written at
 * M0AR + (items - NDTR) and NDTR counts down; HTIF when half the items have come, TCIF after the
 * last, when circular mode (10.3.9) reloads NDTR and starts again at M0AR, and otherwise EN clears.
 * The byte is in memory from the instant it arrives (the machine delivers the arrivals before the
 * CPU's next bus access, so a CPU that reads NDTR finds the bytes it counts). Such a stream is only
 * recognised when the machine has a USART1 (usart1.present, set by its facade).
 *
 * Not modelled (a stream set up for anything else stops the emulation with a fault naming it):
 * memory-to-memory transfers, other peripherals' requests, circular mode for SPI1_TX and
 * double-buffer mode, half-word and word items, bursts, the FIFO's thresholds (FIFO mode moves the
 * bytes at the same rate here), priorities between streams (the two kinds use different streams
 * and never wait for each other here), DMA1. */
#include <stdio.h>

#include "native.h"

#define CR_EN 1u
#define CR_DMEIE (1u << 1)
#define CR_TEIE (1u << 2)
#define CR_HTIE (1u << 3)
#define CR_TCIE (1u << 4)
#define CR_PFCTRL (1u << 5)
#define CR_CIRC (1u << 8)
#define CR_PINC (1u << 9)
#define CR_MINC (1u << 10)
#define CR_DBM (1u << 18)
#define FEIF 1u
#define DMEIF (1u << 2)
#define TEIF (1u << 3)
#define HTIF (1u << 4)
#define TCIF (1u << 5)
#define SPI1_DR 0x4001300Cu
#define USART1_DR 0x40011004u
#define SRAM_LO 0x20000000u /* SRAM1 + SRAM2: what a peripheral-to-memory stream may write */
#define SRAM_HI 0x20020000u
#define FLASH_LO 0x08000000u
#define FLASH_HI 0x08100000u

static const int FLAG_SHIFT[4] = {0, 6, 16, 22};                  /* stream x % 4 in LISR/HISR (10.5.1) */
static const int IRQ_OF_STREAM[8] = {56, 57, 58, 59, 60, 68, 69, 70}; /* table 61 */

static int spi1_tx_stream(int x, uint32_t channel) { return (x == 3 || x == 5) && channel == 3; } /* table 43 */
static int usart1_rx_stream(int x, uint32_t channel) { return (x == 2 || x == 5) && channel == 4; }

static void update_irq(lp_native *n, int x)
{
    const lp_dma_stream *s = &n->dma2.stream[x];
    uint32_t enabled = (s->cr & CR_TCIE ? TCIF : 0u) | (s->cr & CR_HTIE ? HTIF : 0u) |
                       (s->cr & CR_TEIE ? TEIF : 0u) | (s->cr & CR_DMEIE ? DMEIF : 0u);
    lp_irq(n, IRQ_OF_STREAM[x], (s->flags & enabled) || ((s->flags & FEIF) && (s->fcr & 0x80u)));
}

static void detach_usart(lp_native *n, int x)
{
    if (n->usart1.present)
        lp_usart_dma_detached(n, x);
}

static void reset_stream(lp_dma_stream *s)
{
    s->cr = s->ndtr = s->par = s->m0ar = s->m1ar = 0;
    s->fcr = 0x21; /* FS = 100 (FIFO empty), FTH = 01 (10.5.10) */
    s->flags = s->items = 0;
    s->running = s->receiving = 0;
    s->half_at = s->end_at = LP_NEVER;
}

void lp_dma_reset(lp_native *n)
{
    for (int x = 0; x < 8; x++) {
        int was_receiving = n->dma2.stream[x].receiving;
        reset_stream(&n->dma2.stream[x]);
        lp_irq(n, IRQ_OF_STREAM[x], 0);
        if (was_receiving)
            detach_usart(n, x);
    }
}

/* The machine's memory at [address, address + count), NULL outside its arrays. */
static uint8_t *sram_at(lp_native *n, uint64_t address, uint64_t count)
{
    if (n->s.sram && n->s.sram_base <= address && address + count <= n->s.sram_base + n->s.sram_size)
        return n->s.sram + (address - n->s.sram_base);
    return NULL;
}

static const uint8_t *flash_at(lp_native *n, uint64_t address, uint64_t count)
{
    if (n->s.flash && n->s.flash_base <= address && address + count <= n->s.flash_base + n->s.flash_size)
        return n->s.flash + (address - n->s.flash_base);
    return NULL;
}

static int within(uint64_t address, uint64_t count, uint64_t lo, uint64_t hi)
{
    return lo <= address && address + count <= hi;
}

static void stream_fault(lp_native *n, int x, int rx, const char *what)
{
    char message[LP_FAULT_BYTES];
    snprintf(message, sizeof message, "DMA2 stream %d%s: %s", x, rx ? " (USART1_RX)" : "", what);
    lp_fault(n, message);
}

/* ---- time */

static void catch_up(lp_native *n, int x, uint64_t now)
{
    lp_dma_stream *s = &n->dma2.stream[x];
    if (s->half_at != LP_NEVER && now >= s->half_at) {
        s->flags |= HTIF;
        s->half_at = LP_NEVER;
    }
    if (now >= s->end_at) { /* the last item written: 10.3.17 */
        s->flags |= TCIF;
        s->cr &= ~CR_EN;
        s->ndtr = 0;
        s->running = 0;
    }
    update_irq(n, x);
}

void lp_dma_advance(lp_native *n, uint64_t t_ps)
{
    for (int x = 0; x < 8; x++)
        if (n->dma2.stream[x].running)
            catch_up(n, x, t_ps);
}

/* HTIF and TCIF when they may raise an interrupt; without one nothing outside sees them before
 * the CPU reads the stream, and advance catches up then. */
uint64_t lp_dma_next_event(lp_native *n)
{
    uint64_t t = LP_NEVER;
    for (int x = 0; x < 8; x++) {
        const lp_dma_stream *s = &n->dma2.stream[x];
        if (!s->running)
            continue;
        if (s->half_at != LP_NEVER && (s->cr & CR_HTIE) && s->half_at < t)
            t = s->half_at;
        if ((s->cr & CR_TCIE) && s->end_at < t)
            t = s->end_at;
    }
    return t;
}

uint64_t lp_dma_next_change(lp_native *n) { return lp_dma_next_event(n); }

/* ---- USART1_RX */

/* 0 after a fault (the run stops: nothing more changes, as after the Python model's raise) */
static int start_receiving(lp_native *n, int x)
{
    lp_dma_stream *s = &n->dma2.stream[x];
    uint32_t c = s->cr;
    if (((c >> 6) & 3u) != 0 || (c & (CR_DBM | CR_PINC | CR_PFCTRL)) || !(c & CR_MINC)) {
        stream_fault(n, x, 1, "only peripheral-to-memory, incrementing memory, no double buffer is modelled");
        return 0;
    }
    if (((c >> 11) & 3u) || ((c >> 13) & 3u) || ((c >> 21) & 0xFu)) {
        stream_fault(n, x, 1, "only byte items without bursts are modelled");
        return 0;
    }
    if (s->ndtr == 0) {
        s->cr &= ~CR_EN;
        return 1;
    }
    if (!within(s->m0ar, s->ndtr, SRAM_LO, SRAM_HI)) {
        s->flags |= TEIF; /* the CCM or flash: a bus error (2.3.1) */
        s->cr &= ~CR_EN;
        update_irq(n, x);
        return 1;
    }
    if (!sram_at(n, s->m0ar, s->ndtr)) {
        stream_fault(n, x, 1, "a target outside the machine's SRAM array");
        return 0;
    }
    s->items = s->ndtr;
    s->receiving = 1;
    lp_usart_dma_attached(n, x); /* the USART may hand over the byte waiting in RDR at once (lp_dma_rx) */
    return 1;
}

int lp_dma_rx(lp_native *n, int stream, uint32_t byte)
{
    if (stream < 0 || stream >= 8 || !n->dma2.stream[stream].receiving)
        return 0;
    lp_dma_stream *s = &n->dma2.stream[stream];
    *sram_at(n, (uint64_t)s->m0ar + s->items - s->ndtr, 1) = (uint8_t)byte;
    s->ndtr -= 1;
    if (s->items - s->ndtr == s->items / 2 && s->items >= 2)
        s->flags |= HTIF;
    if (s->ndtr == 0) {
        s->flags |= TCIF;
        if (s->cr & CR_CIRC) {
            s->ndtr = s->items; /* 10.3.9: reloaded, on from M0AR */
        } else {
            s->cr &= ~CR_EN;
            s->receiving = 0;
            detach_usart(n, stream);
        }
    }
    update_irq(n, stream);
    return 1;
}

int lp_dma_rx_interrupts(lp_native *n, int stream)
{
    if (stream < 0 || stream >= 8)
        return 0;
    return (n->dma2.stream[stream].cr & (CR_TCIE | CR_HTIE | CR_TEIE)) != 0;
}

/* ---- starting and stopping */

/* 0 after a fault */
static int start(lp_native *n, int x)
{
    lp_dma_stream *s = &n->dma2.stream[x];
    uint64_t now = lp_now(n);
    uint32_t c = s->cr, channel = (c >> 25) & 7u;
    if (usart1_rx_stream(x, channel) && s->par == USART1_DR && n->usart1.present)
        return start_receiving(n, x);
    if (!spi1_tx_stream(x, channel) || s->par != SPI1_DR) {
        stream_fault(n, x, 0, "only SPI1_TX (stream 3 or 5, channel 3, PAR = SPI1_DR) and USART1_RX "
                           "(stream 2 or 5, channel 4, PAR = USART1_DR) are modelled");
        return 0;
    }
    if (((c >> 6) & 3u) != 1 || (c & (CR_CIRC | CR_DBM | CR_PINC | CR_PFCTRL)) || !(c & CR_MINC)) {
        stream_fault(n, x, 0, "only memory-to-peripheral, incrementing memory, no circular or double "
                           "buffer mode is modelled");
        return 0;
    }
    if (((c >> 11) & 3u) || ((c >> 13) & 3u) || ((c >> 21) & 0xFu)) {
        stream_fault(n, x, 0, "only byte items without bursts are modelled");
        return 0;
    }
    if (s->ndtr == 0) {
        s->cr &= ~CR_EN; /* nothing to move */
        return 1;
    }
    if (!within(s->m0ar, s->ndtr, SRAM_LO, SRAM_HI) && !within(s->m0ar, s->ndtr, FLASH_LO, FLASH_HI)) {
        s->flags |= TEIF; /* the CCM: a bus error (2.3.1) */
        s->cr &= ~CR_EN;
        update_irq(n, x);
        return 1;
    }
    const uint8_t *data = sram_at(n, s->m0ar, s->ndtr);
    if (!data)
        data = flash_at(n, s->m0ar, s->ndtr);
    if (!data) {
        stream_fault(n, x, 0, "a source outside the machine's SRAM and flash arrays");
        return 0;
    }
    if (!lp_spi_dma_start(n, data, s->ndtr, now, &s->schedule))
        return 0;
    uint32_t items = s->items = s->ndtr;
    s->running = 1;
    s->end_at = lp_spi_burst_written_at(&s->schedule, items - 1u);
    s->half_at = items >= 2 ? lp_spi_burst_written_at(&s->schedule, (items + 1u) / 2u - 1u) : LP_NEVER;
    catch_up(n, x, now);
    return 1;
}

/* EN cleared by software: the items written so far go out, the rest stay in NDTR. */
static void stop(lp_native *n, int x)
{
    lp_dma_stream *s = &n->dma2.stream[x];
    if (s->receiving) { /* what has come stays in memory, NDTR says how much is left */
        s->receiving = 0;
        detach_usart(n, x);
    } else if (s->running) {
        uint32_t written = lp_spi_burst_written(&s->schedule, lp_now(n));
        lp_spi_dma_truncate(n, written);
        s->ndtr = s->items - written;
        s->running = 0;
    }
    s->flags |= TCIF;
    update_irq(n, x);
}

/* ---- registers */

static uint32_t ndtr(lp_native *n, const lp_dma_stream *s)
{
    return s->running ? s->items - lp_spi_burst_written(&s->schedule, lp_now(n)) : s->ndtr;
}

uint32_t lp_dma_read(lp_native *n, uint32_t offset, uint32_t size)
{
    uint32_t reg = offset & ~3u, word = 0;
    if (reg < 0x10) {
        if (reg == 0x00 || reg == 0x04) /* LISR, HISR */
            for (int k = 0; k < 4; k++)
                word |= n->dma2.stream[k + (reg ? 4 : 0)].flags << FLAG_SHIFT[k];
        return lp_lane(word, offset, size);
    }
    uint32_t x = (reg - 0x10u) / 0x18u, r = (reg - 0x10u) % 0x18u;
    if (x >= 8)
        return 0;
    const lp_dma_stream *s = &n->dma2.stream[x];
    switch (r) {
    case 0: word = s->cr; break;
    case 4: word = ndtr(n, s); break;
    case 8: word = s->par; break;
    case 12: word = s->m0ar; break;
    case 16: word = s->m1ar; break;
    default: word = s->fcr; break;
    }
    return lp_lane(word, offset, size);
}

void lp_dma_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value)
{
    uint32_t reg = offset & ~3u;
    if (reg < 0x10) {
        if (reg == 0x08 || reg == 0x0C) { /* LIFCR, HIFCR: write 1 to clear */
            uint32_t word = lp_merge_write(0, offset, size, value);
            for (int k = 0; k < 4; k++) {
                int x = k + (reg == 0x0C ? 4 : 0);
                n->dma2.stream[x].flags &= ~((word >> FLAG_SHIFT[k]) & 0x3Du);
                update_irq(n, x);
            }
        }
        return;
    }
    uint32_t x = (reg - 0x10u) / 0x18u, r = (reg - 0x10u) % 0x18u;
    if (x >= 8)
        return;
    lp_dma_stream *s = &n->dma2.stream[x];
    if (r == 0) {
        uint32_t was = s->cr & CR_EN, new = lp_merge_write(s->cr, offset, size, value) & 0x0FEFFFFFu;
        if (was) { /* 10.5.5: only EN and the interrupt enables change while the stream runs */
            uint32_t keep = CR_DMEIE | CR_TEIE | CR_HTIE | CR_TCIE | CR_EN;
            s->cr = (s->cr & ~keep) | (new & keep);
            if (!(s->cr & CR_EN))
                stop(n, (int)x);
        } else {
            s->cr = new;
            if ((s->cr & CR_EN) && !start(n, (int)x))
                return;
        }
        update_irq(n, (int)x);
    } else if (!(s->cr & CR_EN)) { /* 10.5.6-10.5.9: the others are write-protected while EN is set */
        switch (r) {
        case 4: s->ndtr = lp_merge_write(s->ndtr, offset, size, value) & 0xFFFFu; break;
        case 8: s->par = lp_merge_write(s->par, offset, size, value); break;
        case 12: s->m0ar = lp_merge_write(s->m0ar, offset, size, value); break;
        case 16: s->m1ar = lp_merge_write(s->m1ar, offset, size, value); break;
        default: s->fcr = (s->fcr & 0x38u) | (lp_merge_write(s->fcr, offset, size, value) & 0x87u); break;
        }
    }
}
