/* DMA2: the state of its eight streams (native_dma.c). */
#ifndef LP_NATIVE_DMA_H
#define LP_NATIVE_DMA_H

#include <stdint.h>

#include "native_spi.h"

typedef struct {
    uint32_t cr, ndtr, par, m0ar, m1ar, fcr;
    uint32_t flags;          /* FEIF, DMEIF, TEIF, HTIF, TCIF at bits 0, 2, 3, 4, 5 */
    uint32_t items;          /* NDTR at the start of the running transfer */
    int running;             /* an SPI1_TX burst is on its way: `schedule` is SPI1's */
    lp_spi_burst schedule;
    uint64_t half_at, end_at; /* HTIF, TCIF due (LP_NEVER: none) */
    int receiving;           /* a USART1_RX stream runs (on the USART's requests) */
} lp_dma_stream;

typedef struct {
    lp_dma_stream stream[8];
} lp_dma;

struct lp_native;

/* USART1 hands a received byte to the USART1_RX stream `stream` (lp_usart_dma_attached):
 * 1 when taken (written to memory, NDTR counted down). */
int lp_dma_rx(struct lp_native *n, int stream, uint32_t byte);
/* Whether that stream may raise an interrupt with any byte (TCIE, HTIE, TEIE). */
int lp_dma_rx_interrupts(struct lp_native *n, int stream);

#endif
