/* OTG_FS in device mode: its state and the host side's calls (native_otg_fs.c). */
#ifndef LP_NATIVE_OTG_FS_H
#define LP_NATIVE_OTG_FS_H

#include <stdint.h>

#define LP_OTG_EPS 4u          /* EP0 and 3 IN + 3 OUT (RM0090 34.2) */
#define LP_OTG_FIFO_WORDS 320u /* 1.25 KB of data FIFO RAM (34.11) */

typedef struct {
    uint32_t ctl;    /* DxEPCTL as it reads (NAKSTS, DPID and EPENA included; write-only bits 0) */
    uint32_t intr;   /* DxEPINT */
    uint32_t tsiz;   /* DxEPTSIZ */
    uint32_t toggle; /* the data PID of the next packet: 0 DATA0, 1 DATA1 */
} lp_otg_ep;

typedef struct {
    uint32_t words[LP_OTG_FIFO_WORDS];
    uint32_t head, count; /* a ring of `count` words from `head` */
} lp_otg_fifo;

typedef struct {
    int present; /* the machine has an OTG_FS (lp_otg_connect) */
    uint32_t gotgctl, gahbcfg, gusbcfg, gintsts, gintmsk, grxfsiz, dieptxf0, gccfg, cid, hptxfsiz;
    uint32_t dieptxf[LP_OTG_EPS - 1u];
    uint32_t dcfg, dctl, dsts, diepmsk, doepmsk, daintmsk, diepempmsk, dvbusdis, dvbuspulse, pcgcctl;
    lp_otg_ep in[LP_OTG_EPS], out[LP_OTG_EPS];
    lp_otg_fifo rx;                /* the RxFIFO: status words and their data words, in order */
    uint32_t rx_data_left;         /* data words of the entry popped last, still to be read */
    lp_otg_fifo tx[LP_OTG_EPS];    /* TxFIFO 0..3 */
    uint32_t address;              /* the address the device answers on */
    uint32_t address_pending;      /* DCFG.DAD written: taken after the next EP0 IN completes */
    uint32_t bus_reset_seen;       /* a bus reset since the connection (the device answers) */
    uint64_t generation;           /* model resets (system resets): the host sees a new device */
    uint64_t naks, stalls, setups, out_packets, in_packets, toggle_mismatches, rx_underflows;
} lp_otg_fs;

struct lp_native;

/* The facade's calls (latpanel/emu/stm32f4/otg_fs.py). Handshakes as firmware/ports/host/lp_usb_host.h:
 * 0 ACK (IN: data), 1 NAK, -1 STALL, -2 no handshake (not attached, wrong address, endpoint not
 * active, a packet over wMaxPacketSize, a buffer too small); 2 (OUT only) ACKed and dropped by the
 * device: its data PID was not the one the endpoint expected (a retransmission, USB 2.0 8.6.4). */
void lp_otg_connect(struct lp_native *n);
int lp_otg_attached(struct lp_native *n); /* the DP pull-up is on (see native_otg_fs.c) */
void lp_otg_bus_reset(struct lp_native *n, int ended); /* 0: reset signalling starts, 1: it ended */
int lp_otg_setup(struct lp_native *n, uint32_t address, const uint8_t *setup);
/* pid: the host's data PID (0/1), or -1 to send whatever the endpoint expects */
int lp_otg_out(struct lp_native *n, uint32_t address, uint32_t ep, int pid, const uint8_t *data, uint32_t len);
/* *pid: the data PID the device sent (0/1) */
int lp_otg_in(struct lp_native *n, uint32_t address, uint32_t ep, uint8_t *buf, uint32_t cap, uint32_t *len,
              int *pid);
uint32_t lp_otg_address(struct lp_native *n);
uint64_t lp_otg_generation(struct lp_native *n);
/* counters: 0 naks, 1 stalls, 2 setups, 3 out packets, 4 in packets, 5 toggle mismatches, 6 RxFIFO
 * reads with nothing in it; 7 the words in the RxFIFO now */
uint64_t lp_otg_counter(struct lp_native *n, int which);

#endif
