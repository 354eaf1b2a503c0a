/* USART1: its state, its receive queue and its transmitted frames (native_usart.c). */
#ifndef LP_NATIVE_USART_H
#define LP_NATIVE_USART_H

#include <stdint.h>

#define LP_USART_RX_RING 65536u    /* bytes of the receive queue held in C (the rest wait in the facade) */
#define LP_USART_TX_ENTRIES 4096u  /* frames sent and not yet drained into the facade's tx_sink */

typedef struct {
    int present;     /* the machine has a USART1 (lp_usart_connect): DMA2 recognises USART1_RX streams;
                      * without, the model is never due (lp_native_init leaves it zeroed) */
    int dma_stream;  /* the DMA2 stream attached to USART1_RX, -1: none */
    uint32_t sr, brr, cr1, cr2, cr3, gtpr;
    uint32_t rdr;
    uint32_t sr_seen;       /* error flags an SR read saw (cleared by the next DR read) */
    uint32_t tdr, tdr_full; /* TDR, and whether it holds a byte */
    uint32_t shift, shift_idle; /* what the shift register sends: a byte, or the idle frame */
    uint64_t shift_end;     /* end of the frame being sent, LP_NEVER: shift register empty */
    /* receive: the bytes offered and not yet arrived are rx[rx_head ..] (rx_count of them), then
     * rx_outside more in the facade's overflow buffer, moved in by lp_usart_push */
    uint64_t rx_next;       /* arrival of the first queued byte, LP_NEVER: none queued */
    uint64_t rx_line_free;  /* end of the last frame on the RX line */
    uint64_t rx_lost;
    uint64_t rx_outside;
    uint64_t rx_drops;      /* times the queue was dropped: the facade then drops its overflow too */
    uint32_t rx_head, rx_count;
    uint8_t rx[LP_USART_RX_RING];
    /* transmit: the frames sent, in order, for the facade's tx_sink */
    uint32_t tx_count;
    uint64_t tx_lost;       /* frames sent with the buffer full and no tx_full callback to drain it */
    uint64_t tx_t[LP_USART_TX_ENTRIES];
    uint16_t tx_byte[LP_USART_TX_ENTRIES];
} lp_usart;

struct lp_native;

/* DMA2 (native_dma.c): a USART1_RX stream started (a byte waiting in RDR is handed over at once,
 * as DMAR requests while RXNE is set) or stopped. */
void lp_usart_dma_attached(struct lp_native *n, int stream);
void lp_usart_dma_detached(struct lp_native *n, int stream);

/* The facade (latpanel/emu/stm32f4/usart.py) */
void lp_usart_connect(struct lp_native *n); /* the machine has a USART1 */
/* `count` bytes put on the RX line now: 1 when the receiver takes them (queued: rx_outside grows
 * by count, the facade pushes them with lp_usart_push), 0 when they are lost (counted) */
int lp_usart_offer(struct lp_native *n, uint64_t count);
/* Queued bytes from the facade's overflow into the ring: how many it took (room, rx_outside) */
uint32_t lp_usart_push(struct lp_native *n, const uint8_t *data, uint32_t count);
uint64_t lp_usart_backlog(struct lp_native *n);  /* bytes offered that have not arrived */
uint64_t lp_usart_rx_lost(struct lp_native *n);
uint64_t lp_usart_rx_drops(struct lp_native *n);
/* The frames sent since the last drain, oldest first (at most max): how many were copied */
uint32_t lp_usart_tx_drain(struct lp_native *n, uint16_t *bytes, uint64_t *t_ps, uint32_t max);

#endif
