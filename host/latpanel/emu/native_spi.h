/* SPI1: its state, and the schedule of a DMA burst through its TX buffer (native_spi.c), which
 * DMA2 (native_dma.c) reads its NDTR and flags off. */
#ifndef LP_NATIVE_SPI_H
#define LP_NATIVE_SPI_H

#include <stdint.h>

#define LP_BURST_BYTES 65536u /* NDTR is 16 bits: a burst is at most 65535 bytes */

/* A DMA stream's bytes through the TX buffer, back to back from `start`: byte k has left the shift
 * register at end(k) = start + ceil((k + 1) * cycles_per_byte * 1e12 / hz) ps. */
typedef struct {
    uint64_t requested;       /* the stream started: byte 0 written into DR */
    uint64_t start;           /* byte 0's first bit (the end of a frame still shifting, else requested) */
    uint64_t cycles_per_byte; /* PCLK2 cycles */
    uint64_t hz;              /* PCLK2 */
    uint32_t count;           /* bytes (1 .. 65535) */
} lp_spi_burst;

typedef struct {
    uint32_t cr1, cr2;
    uint32_t flags; /* RXNE, CRCERR, MODF, OVR (TXE and BSY follow the buffers) */
    uint32_t crcpr, i2scfgr, i2spr;
    int has_txbuf;
    uint32_t txbuf, rdr;
    int dr_read, modf_seen; /* the halves of the OVR and MODF clearing sequences */
    /* the frame being shifted (the CPU's DR writes) */
    int has_frame;
    uint32_t frame_value, frame_nbits;
    uint64_t frame_t0, frame_end, frame_ps_per_bit;
    /* back-to-back frames: frame ends at burst_start + ceil(burst_cycles / burst_hz) */
    int has_burst;
    uint64_t burst_start, burst_hz;
    uint64_t burst_cycles;
    /* the DMA burst */
    int has_dma;
    lp_spi_burst dma;
    uint64_t dma_ps_per_bit;
    uint8_t dma_data[LP_BURST_BYTES];
} lp_spi;

struct lp_native;

/* The schedule (any burst, also a copy the DMA stream keeps). */
uint64_t lp_spi_burst_end(const lp_spi_burst *b, uint32_t k);        /* byte k has left the shift register */
uint64_t lp_spi_burst_written_at(const lp_spi_burst *b, uint32_t k); /* the DMA writes byte k into DR */
uint32_t lp_spi_burst_written(const lp_spi_burst *b, uint64_t t);    /* bytes written into DR by t */

/* DMA2's side: a stream starts with `count` bytes at `now` (copied); 0 after a fault (lp_fault
 * called), else 1 with the schedule in *out. */
int lp_spi_dma_start(struct lp_native *n, const uint8_t *data, uint32_t count, uint64_t now, lp_spi_burst *out);
/* The stream stopped by software: only the first `count` bytes go out. */
void lp_spi_dma_truncate(struct lp_native *n, uint32_t count);

/* When the frame being shifted ends (TXE refills, BSY clears), LP_NEVER without one (spi.frame_end()). */
uint64_t lp_spi_frame_end(struct lp_native *n);

#endif
