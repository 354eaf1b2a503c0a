/* OTG_FS at 0x50000000 (AHB2, 256 KB of address space), IRQ 67: the USB on-the-go full-speed core
 * in device mode, written from RM0090 (Rev 19) chapter 34: the registers of 34.16 (global 34.16.2,
 * device 34.16.4, PCGCCTL 34.16.5), the data FIFOs of 34.11 and the device programming model of
 * 34.17.5-34.17.6 as the core carries it out. The host side of the bus is the facade's
 * (latpanel/emu/stm32f4/otg_fs.py, and latpanel.emu.usb, which drives it as a host controller
 * does): one call per bus transaction, answered with the handshake the core would give.
 *
 * What it does:
 * - Attachment: the DP pull-up is on while GCCFG.PWRDWN is set, DCTL.SDIS clear, the core is in
 *   device mode (GUSBCFG.FHMOD clear; FDMOD or the ID pin, taken as high: a B-device), PCGCCTL does
 *   not stop the clocks, and VBUS is valid. The board has no VBUS on PA9 (it is USART1_TX), so VBUS
 *   is valid only with GCCFG.NOVBUSSENS (34.16.2: the B-session taken as valid); with sensing on,
 *   the device never attaches. The RCC side (OTGFSEN, the 48 MHz from PLLQ) and the pins (PA11/PA12
 *   in AF10) are Python models and are checked by the facade.
 * - Bus reset: GINTSTS.USBRST when the host starts reset signalling, ENUMDNE with DSTS.ENUMSPD = full
 *   speed when it ends; the device then answers on address 0. The firmware does the rest
 *   (34.17.5 "Endpoint initialization on USB reset").
 * - Address: DCFG.DAD, taken after the next zero-length IN on EP0 completes (the status stage of
 *   SET_ADDRESS: the core defers it itself, 34.17.5 "on SetAddress command"); a transaction to
 *   any other address gets no handshake.
 * - SETUP (always ACKed, 8.5.3 of USB 2.0): two RxFIFO entries, "SETUP data packet received" with
 *   the 8 bytes and "SETUP transaction completed" (popping it sets DOEPINT0.STUP); DOEPTSIZ0.STUPCNT
 *   counts down; EP0's STALL is cleared in both directions, and both NAK (NAKSTS) until the
 *   firmware arms them again (with CNAK); both data toggles to DATA1. The silicon pushes "SETUP
 *   completed" at the first token of the next stage; here it comes with the data at once.
 * - OUT: STALL when DOEPCTLx.STALL; NAK when the endpoint is not enabled (EPENA), NAK-set (NAKSTS),
 *   the global OUT NAK is on (DCTL.SGONAK), PKTCNT is 0, or the RxFIFO (GRXFSIZ words) has no room
 *   for the entry; else an "OUT data packet received" entry (EPNUM, BCNT, DPID, then the bytes as
 *   words), PKTCNT and XFRSIZ counted down, and at the last packet (PKTCNT 0, or a short packet) an
 *   "OUT transfer completed" entry, EPENA cleared and NAKSTS set: popping that entry sets
 *   DOEPINTx.XFRC. The data toggle: a packet whose PID is not the endpoint's DPID is ACKed and
 *   dropped (a retransmission, USB 2.0 8.6.4).
 * - IN: STALL when DIEPCTLx.STALL; NAK when not enabled, NAK-set, the global IN NAK is on, PKTCNT is
 *   0, or the TxFIFO does not yet hold the packet's min(XFRSIZ, MPSIZ) bytes; else the packet leaves
 *   the FIFO (whole words), with the endpoint's DPID, PKTCNT and XFRSIZ count down, and at PKTCNT 0
 *   EPENA clears and DIEPINTx.XFRC is set. Endpoint x sends from TxFIFO TXFNUM (EP0: 0), and a write
 *   to DFIFO window x (+0x1000 x (x + 1)) pushes into that FIFO (34.16.1); reading any window pops
 *   the RxFIFO, GRXSTSP pops a status word, GRXSTSR peeks at it.
 * - The endpoint registers: SNAK/CNAK, SD0PID/SD1PID (the toggle; DPID reads it on data endpoints),
 *   EPENA, EPDIS (disables an enabled endpoint at once: EPDISD; an OUT endpoint only in global OUT
 *   NAK, 34.17.6, else the run stops with a fault; EP0 OUT cannot be disabled), STALL (on EP0 set by
 *   the firmware, cleared by a SETUP), INEPNE at once on SNAK; DAINT from the endpoints' flags and
 *   DIEPMSK/DOEPMSK (TXFE with DIEPEMPMSK), GINTSTS.IEPINT/OEPINT from DAINT and DAINTMSK,
 *   GINTSTS.RXFLVL while a status word waits at the RxFIFO's head; the interrupt line is
 *   GAHBCFG.GINTMSK and (GINTSTS & GINTMSK).
 * - GRSTCTL: CSRST (every register but GUSBCFG, GCCFG and PCGCCTL to its reset value, the FIFOs
 *   emptied, the device off the bus until the host resets it), RXFFLSH, TXFFLSH with TXFNUM (0x10:
 *   all) happen at once and read back 0; AHBIDL always reads 1.
 * - FIFO RAM: the RxFIFO and the TxFIFOs in use (0, and TXFNUM of the active IN endpoints) must lie
 *   within the 320 words without overlapping, each TxFIFO at least 16 words deep (34.11); a host
 *   transaction with them otherwise stops the run with a fault naming the registers. A push into a
 *   full TxFIFO stops it too.
 *
 * Left out: bit timing and the 1 ms frames (SOF, DSTS.FNSOF, EOPF; the host side is untimed: every
 * transaction happens between two runs of the CPU), where the FIFOs sit in the RAM beyond their
 * sizes and start addresses (no data is stored there: each FIFO is a queue of its own), the
 * direct FIFO RAM access at +0x20000, OTG host mode and its registers (0x400-0x7FF read 0),
 * OTG SRP/HNP (GOTGCTL, GOTGINT), isochronous transfers (EONUM, frame parity, incomplete-ISO
 * interrupts), suspend, resume, remote wakeup and LPM (USBSUSP, ESUSP, WKUPINT are never set),
 * VBUS sensing (see attachment), the TxFIFO empty level (TXFE means empty), DMA (the FS core has
 * none), timeouts (TOC), babble and CRC errors (the bus is clean), NZLSOHSK, the DCTL test modes,
 * the clocks' own timing (a soft reset or a flush is over at once). */
#include <string.h>

#include "native.h"

#define IRQ_NUMBER 67

/* GINTSTS */
#define GINT_CMOD (1u << 0)
#define GINT_RXFLVL (1u << 4)
#define GINT_NPTXFE (1u << 5)
#define GINT_GINAKEFF (1u << 6)
#define GINT_GONAKEFF (1u << 7)
#define GINT_USBRST (1u << 12)
#define GINT_ENUMDNE (1u << 13)
#define GINT_IEPINT (1u << 18)
#define GINT_OEPINT (1u << 19)
#define GINT_PTXFE (1u << 26)
/* rc_w1: MMIS, SOF, ESUSP, USBSUSP, USBRST, ENUMDNE, ISOODRP, EOPF, IISOIXFR, IPXFR, CIDSCHG,
 * DISCINT, SRQINT, WKUPINT */
#define GINT_RC_W1 (0x2u | 0x8u | (0x3Fu << 10) | (0x3u << 20) | (0xFu << 28))
/* GRSTCTL */
#define GRST_CSRST (1u << 0)
#define GRST_RXFFLSH (1u << 4)
#define GRST_TXFFLSH (1u << 5)
#define GRST_AHBIDL (1u << 31)
/* GUSBCFG, GCCFG, GOTGCTL */
#define GUSB_FHMOD (1u << 29)
#define GCC_PWRDWN (1u << 16)
#define GCC_NOVBUSSENS (1u << 21)
#define GOTG_CIDSTS (1u << 16)
#define GOTG_BSVLD (1u << 19)
/* DCTL */
#define DCTL_SDIS (1u << 1)
#define DCTL_GINSTS (1u << 2)
#define DCTL_GONSTS (1u << 3)
#define DCTL_SGINAK (1u << 7)
#define DCTL_CGINAK (1u << 8)
#define DCTL_SGONAK (1u << 9)
#define DCTL_CGONAK (1u << 10)
#define DCTL_STORED (0x1u | 0x2u | (0x7u << 4) | (1u << 11)) /* RWUSIG, SDIS, TCTL, POPRGDNE */
/* PCGCCTL */
#define PCG_STOPPED 0x3u /* STPPCLK, GATEHCLK */
/* DxEPCTL */
#define CTL_MPSIZ 0x7FFu
#define CTL_USBAEP (1u << 15)
#define CTL_DPID (1u << 16)
#define CTL_NAKSTS (1u << 17)
#define CTL_EPTYP (3u << 18)
#define CTL_SNPM (1u << 20)
#define CTL_STALL (1u << 21)
#define CTL_TXFNUM (0xFu << 22)
#define CTL_CNAK (1u << 26)
#define CTL_SNAK (1u << 27)
#define CTL_SD0PID (1u << 28)
#define CTL_SD1PID (1u << 29)
#define CTL_EPDIS (1u << 30)
#define CTL_EPENA (1u << 31)
/* DxEPINT */
#define INT_XFRC (1u << 0)
#define INT_EPDISD (1u << 1)
#define INT_STUP (1u << 3)
#define INT_INEPNE (1u << 6)
#define INT_TXFE (1u << 7)
/* RxFIFO status words (device mode) */
#define PKT_OUT_DATA 2u
#define PKT_OUT_DONE 3u
#define PKT_SETUP_DONE 4u
#define PKT_SETUP_DATA 6u

static lp_otg_fs *otg(lp_native *n) { return &n->otg_fs; }

/* ---- FIFOs */

static uint32_t fifo_room(const lp_otg_fifo *f, uint32_t capacity)
{
    return f->count >= capacity ? 0u : capacity - f->count;
}

static void fifo_push(lp_otg_fifo *f, uint32_t word)
{
    f->words[(f->head + f->count) % LP_OTG_FIFO_WORDS] = word;
    f->count++;
}

static uint32_t fifo_pop(lp_otg_fifo *f)
{
    uint32_t w = f->words[f->head];
    f->head = (f->head + 1u) % LP_OTG_FIFO_WORDS;
    f->count--;
    return w;
}

static void fifo_clear(lp_otg_fifo *f) { f->head = f->count = 0; }

static uint32_t depth_of(uint32_t txf) { return txf >> 16; }
static uint32_t start_of(uint32_t txf) { return txf & 0xFFFFu; }

static uint32_t rx_capacity(const lp_otg_fs *o)
{
    uint32_t d = o->grxfsiz & 0xFFFFu;
    return d < LP_OTG_FIFO_WORDS ? d : LP_OTG_FIFO_WORDS;
}

static uint32_t txf_reg(const lp_otg_fs *o, unsigned f) { return f == 0u ? o->dieptxf0 : o->dieptxf[f - 1u]; }

static uint32_t tx_capacity(const lp_otg_fs *o, unsigned f)
{
    uint32_t d = depth_of(txf_reg(o, f));
    return d < LP_OTG_FIFO_WORDS ? d : LP_OTG_FIFO_WORDS;
}

/* The TxFIFO IN endpoint x sends from and DFIFO window x pushes into; -1: none (TXFNUM > 3). */
static int tx_fifo_of(const lp_otg_fs *o, unsigned x)
{
    unsigned f = x == 0u ? 0u : (o->in[x].ctl & CTL_TXFNUM) >> 22;
    return f < LP_OTG_EPS ? (int)f : -1;
}

/* 34.11: the FIFOs in use within the 320 words, not overlapping, each TxFIFO >= 16 words. */
static int fifo_ram_ok(lp_native *n)
{
    lp_otg_fs *o = otg(n);
    uint32_t lo[1 + LP_OTG_EPS], hi[1 + LP_OTG_EPS];
    unsigned k = 0;
    int used[LP_OTG_EPS] = {1, 0, 0, 0};
    lo[k] = 0;
    hi[k++] = o->grxfsiz & 0xFFFFu;
    for (unsigned x = 1; x < LP_OTG_EPS; x++) {
        if (o->in[x].ctl & CTL_USBAEP) {
            int f = tx_fifo_of(o, x);
            if (f < 0) {
                lp_fault(n, "OTG_FS: an active IN endpoint names a TxFIFO the core does not have (DIEPCTLx.TXFNUM)");
                return 0;
            }
            used[f] = 1;
        }
    }
    for (unsigned f = 0; f < LP_OTG_EPS; f++) {
        if (used[f]) {
            uint32_t r = txf_reg(o, f);
            if (depth_of(r) < 16u) {
                lp_fault(n, "OTG_FS: a TxFIFO in use is less than 16 words deep (DIEPTXF0/DIEPTXFx, RM0090 34.11)");
                return 0;
            }
            lo[k] = start_of(r);
            hi[k++] = start_of(r) + depth_of(r);
        }
    }
    for (unsigned i = 0; i < k; i++) {
        if (hi[i] <= lo[i] || hi[i] > LP_OTG_FIFO_WORDS) {
            lp_fault(n, "OTG_FS: the data FIFOs do not fit the 320 words of FIFO RAM (GRXFSIZ, DIEPTXF0/x, RM0090 34.11)");
            return 0;
        }
        for (unsigned j = 0; j < i; j++) {
            if (lo[i] < hi[j] && lo[j] < hi[i]) {
                lp_fault(n, "OTG_FS: two data FIFOs overlap in the FIFO RAM (GRXFSIZ, DIEPTXF0/x, RM0090 34.11)");
                return 0;
            }
        }
    }
    return 1;
}

/* ---- state as it reads */

static uint32_t in_int(const lp_otg_fs *o, unsigned x)
{
    int f = tx_fifo_of(o, x);
    return o->in[x].intr | (f >= 0 && o->tx[f].count == 0u ? INT_TXFE : 0u);
}

static uint32_t daint(const lp_otg_fs *o)
{
    uint32_t v = 0;
    for (unsigned x = 0; x < LP_OTG_EPS; x++) {
        uint32_t in_mask = (o->diepmsk & ~INT_TXFE) | ((o->diepempmsk >> x) & 1u ? INT_TXFE : 0u);
        if (in_int(o, x) & in_mask) {
            v |= 1u << x;
        }
        if (o->out[x].intr & o->doepmsk) {
            v |= 1u << (16u + x);
        }
    }
    return v;
}

static int rx_status_waiting(const lp_otg_fs *o) { return o->rx.count > 0u && o->rx_data_left == 0u; }

static uint32_t gintsts(const lp_otg_fs *o)
{
    uint32_t v = o->gintsts | GINT_NPTXFE | GINT_PTXFE; /* host-mode flags: their reset value */
    if (o->gusbcfg & GUSB_FHMOD) {
        v |= GINT_CMOD;
    }
    if (rx_status_waiting(o)) {
        v |= GINT_RXFLVL;
    }
    if (o->dctl & DCTL_GINSTS) {
        v |= GINT_GINAKEFF;
    }
    if (o->dctl & DCTL_GONSTS) {
        v |= GINT_GONAKEFF;
    }
    uint32_t d = daint(o) & o->daintmsk;
    if (d & 0xFFFFu) {
        v |= GINT_IEPINT;
    }
    if (d >> 16) {
        v |= GINT_OEPINT;
    }
    return v;
}

static void update_irq(lp_native *n)
{
    lp_otg_fs *o = otg(n);
    lp_irq(n, IRQ_NUMBER, (o->gahbcfg & 1u) && (gintsts(o) & o->gintmsk));
}

static uint32_t mps_of(const lp_otg_fs *o, int in, unsigned x)
{
    static const uint32_t ep0[4] = {64, 32, 16, 8};
    if (x == 0u) {
        return ep0[o->in[0].ctl & 3u]; /* DOEPCTL0.MPSIZ mirrors DIEPCTL0's */
    }
    return (in ? o->in[x].ctl : o->out[x].ctl) & CTL_MPSIZ;
}

static void show_toggle(lp_otg_ep *e, unsigned x)
{
    if (x != 0u) {
        e->ctl = (e->ctl & ~CTL_DPID) | (e->toggle ? CTL_DPID : 0u);
    }
}

/* ---- reset */

static void reset_core(lp_otg_fs *o, int soft)
{
    uint32_t gusbcfg = o->gusbcfg, gccfg = o->gccfg, pcgcctl = o->pcgcctl;
    o->gotgctl = 0;
    o->gahbcfg = 0;
    o->gusbcfg = 0x00000A00u;
    o->gintsts = 0;
    o->gintmsk = 0;
    o->grxfsiz = 0x200u;
    o->dieptxf0 = 0x200u;
    o->gccfg = 0;
    o->cid = 0x00001200u;
    o->hptxfsiz = 0x02000600u;
    o->dieptxf[0] = 0x02000400u;
    o->dieptxf[1] = 0x02000600u;
    o->dieptxf[2] = 0x02000800u;
    o->dcfg = 0x02200000u;
    o->dctl = 0;
    o->dsts = 0x00000010u;
    o->diepmsk = o->doepmsk = o->daintmsk = o->diepempmsk = 0;
    o->dvbusdis = 0x17D7u;
    o->dvbuspulse = 0x5B8u;
    o->pcgcctl = 0;
    for (unsigned x = 0; x < LP_OTG_EPS; x++) {
        memset(&o->in[x], 0, sizeof o->in[x]);
        memset(&o->out[x], 0, sizeof o->out[x]);
        fifo_clear(&o->tx[x]);
    }
    o->in[0].ctl = o->out[0].ctl = CTL_USBAEP;
    fifo_clear(&o->rx);
    o->rx_data_left = 0;
    o->address = o->address_pending = 0;
    o->bus_reset_seen = 0;
    if (soft) { /* CSRST keeps these (34.16.2) */
        o->gusbcfg = gusbcfg;
        o->gccfg = gccfg;
        o->pcgcctl = pcgcctl;
    }
}

void lp_otg_reset(lp_native *n)
{
    lp_otg_fs *o = otg(n);
    reset_core(o, 0);
    o->generation++;
    lp_irq(n, IRQ_NUMBER, 0);
}

/* ---- register reads */

static uint32_t pop_status(lp_otg_fs *o)
{
    if (o->rx.count == 0u) {
        o->rx_underflows++;
        return 0;
    }
    uint32_t w = fifo_pop(&o->rx);
    if (o->rx_data_left > 0u) { /* the firmware skipped data words: this one is data (garbage, as on the chip) */
        o->rx_data_left--;
        return w;
    }
    unsigned x = w & 0xFu, kind = (w >> 17) & 0xFu;
    o->rx_data_left = (((w >> 4) & 0x7FFu) + 3u) / 4u;
    if (x < LP_OTG_EPS && kind == PKT_OUT_DONE) {
        o->out[x].intr |= INT_XFRC;
    } else if (x == 0u && kind == PKT_SETUP_DONE) {
        o->out[0].intr |= INT_STUP;
    }
    return w;
}

static uint32_t pop_data(lp_otg_fs *o)
{
    if (o->rx.count == 0u) {
        o->rx_underflows++;
        return 0;
    }
    if (o->rx_data_left > 0u) {
        o->rx_data_left--;
    }
    return fifo_pop(&o->rx);
}

uint32_t lp_otg_read(lp_native *n, uint32_t offset, uint32_t size)
{
    lp_otg_fs *o = otg(n);
    uint32_t reg = offset & ~3u, word = 0;
    if (reg >= 0x1000u && reg < 0x11000u) {
        word = pop_data(o);
        update_irq(n);
        return lp_lane(word, offset, size);
    }
    if (reg >= 0x900u && reg < 0x900u + 0x20u * LP_OTG_EPS) {
        unsigned x = (reg - 0x900u) / 0x20u;
        switch (reg & 0x1Fu) {
        case 0x00: word = o->in[x].ctl; break;
        case 0x08: word = in_int(o, x); break;
        case 0x10: word = o->in[x].tsiz; break;
        case 0x18: {
            int f = tx_fifo_of(o, x);
            word = f < 0 ? 0u : fifo_room(&o->tx[f], tx_capacity(o, (unsigned)f));
            break;
        }
        default: break;
        }
        return lp_lane(word, offset, size);
    }
    if (reg >= 0xB00u && reg < 0xB00u + 0x20u * LP_OTG_EPS) {
        unsigned x = (reg - 0xB00u) / 0x20u;
        switch (reg & 0x1Fu) {
        case 0x00: word = o->out[x].ctl; break;
        case 0x08: word = o->out[x].intr; break;
        case 0x10: word = o->out[x].tsiz; break;
        default: break;
        }
        return lp_lane(word, offset, size);
    }
    switch (reg) {
    case 0x000: word = o->gotgctl | GOTG_CIDSTS | (o->gccfg & GCC_NOVBUSSENS ? GOTG_BSVLD : 0u); break;
    case 0x008: word = o->gahbcfg; break;
    case 0x00C: word = o->gusbcfg; break;
    case 0x010: word = GRST_AHBIDL; break;
    case 0x014: word = gintsts(o); break;
    case 0x018: word = o->gintmsk; break;
    case 0x01C: word = rx_status_waiting(o) ? o->rx.words[o->rx.head] : 0u; break;
    case 0x020:
        word = pop_status(o);
        update_irq(n);
        break;
    case 0x024: word = o->grxfsiz; break;
    case 0x028: word = o->dieptxf0; break;
    case 0x02C: word = 0x00080200u; break; /* HNPTXSTS: host mode */
    case 0x038: word = o->gccfg; break;
    case 0x03C: word = o->cid; break;
    case 0x100: word = o->hptxfsiz; break;
    case 0x104: case 0x108: case 0x10C: word = o->dieptxf[(reg - 0x104u) / 4u]; break;
    case 0x800: word = o->dcfg; break;
    case 0x804: word = o->dctl; break;
    case 0x808: word = o->dsts; break;
    case 0x810: word = o->diepmsk; break;
    case 0x814: word = o->doepmsk; break;
    case 0x818: word = daint(o); break;
    case 0x81C: word = o->daintmsk; break;
    case 0x828: word = o->dvbusdis; break;
    case 0x82C: word = o->dvbuspulse; break;
    case 0x834: word = o->diepempmsk; break;
    case 0xE00: word = o->pcgcctl; break;
    default: break;
    }
    return lp_lane(word, offset, size);
}

/* ---- register writes */

/* The write-1 bits DIEPCTLx and DOEPCTLx share (34.16.4): CNAK / SNAK clear and set NAKSTS,
 * SD0PID / SD1PID set the data toggle (data endpoints only), EPENA enables; the endpoint's ctl
 * with them applied. */
static uint32_t ctl_set_clear_bits(lp_otg_ep *e, unsigned x, uint32_t v, uint32_t ctl)
{
    if (v & CTL_CNAK) {
        ctl &= ~CTL_NAKSTS;
    }
    if (v & CTL_SNAK) {
        ctl |= CTL_NAKSTS;
    }
    if (x != 0u && (v & CTL_SD0PID)) {
        e->toggle = 0;
    }
    if (x != 0u && (v & CTL_SD1PID)) {
        e->toggle = 1;
    }
    if (v & CTL_EPENA) {
        ctl |= CTL_EPENA;
    }
    return ctl;
}

static void in_ctl_write(lp_native *n, unsigned x, uint32_t v)
{
    lp_otg_fs *o = otg(n);
    lp_otg_ep *e = &o->in[x];
    uint32_t rw = x == 0u ? (3u | CTL_TXFNUM) : (CTL_MPSIZ | CTL_USBAEP | CTL_EPTYP | CTL_STALL | CTL_TXFNUM);
    uint32_t ctl = (e->ctl & ~rw) | (v & rw);
    if (x == 0u) {
        ctl |= CTL_USBAEP | (v & CTL_STALL); /* EP0: STALL only set here, cleared by a SETUP */
        ctl &= ~CTL_TXFNUM;                  /* EP0 uses TxFIFO 0 */
    }
    (void)n;
    ctl = ctl_set_clear_bits(e, x, v, ctl);
    if (v & CTL_SNAK) {
        e->intr |= INT_INEPNE; /* the NAK is in effect at once */
    }
    if ((v & CTL_EPDIS) && (ctl & CTL_EPENA)) {
        ctl &= ~CTL_EPENA;
        e->intr |= INT_EPDISD;
    }
    e->ctl = ctl;
    show_toggle(e, x);
}

static void out_ctl_write(lp_native *n, unsigned x, uint32_t v)
{
    lp_otg_fs *o = otg(n);
    lp_otg_ep *e = &o->out[x];
    uint32_t rw = x == 0u ? CTL_SNPM : (CTL_MPSIZ | CTL_USBAEP | CTL_EPTYP | CTL_SNPM | CTL_STALL);
    uint32_t ctl = (e->ctl & ~rw) | (v & rw);
    if (x == 0u) {
        ctl = (ctl & ~3u) | (o->in[0].ctl & 3u); /* MPSIZ: DIEPCTL0's */
        ctl |= CTL_USBAEP | (v & CTL_STALL);
    }
    ctl = ctl_set_clear_bits(e, x, v, ctl);
    if (x != 0u && (v & CTL_EPDIS) && (ctl & CTL_EPENA)) {
        if (!(o->dctl & DCTL_GONSTS)) {
            lp_fault(n, "OTG_FS: an OUT endpoint disabled (DOEPCTLx.EPDIS) outside the global OUT NAK (RM0090 34.17.6)");
        }
        ctl &= ~CTL_EPENA;
        e->intr |= INT_EPDISD;
    }
    e->ctl = ctl;
    show_toggle(e, x);
}

static void flush_tx(lp_otg_fs *o, uint32_t which)
{
    for (unsigned f = 0; f < LP_OTG_EPS; f++) {
        if (which == 0x10u || which == f) {
            fifo_clear(&o->tx[f]);
        }
    }
}

void lp_otg_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value)
{
    lp_otg_fs *o = otg(n);
    uint32_t reg = offset & ~3u;
    if (reg >= 0x1000u && reg < 0x11000u) {
        unsigned x = (reg - 0x1000u) / 0x1000u;
        int f = x < LP_OTG_EPS ? tx_fifo_of(o, x) : -1;
        if (f < 0 || (x != 0u && f == 0)) {
            lp_fault(n, "OTG_FS: a DFIFO write for an IN endpoint without a TxFIFO of its own (DIEPCTLx.TXFNUM)");
        } else if (fifo_room(&o->tx[f], tx_capacity(o, (unsigned)f)) == 0u) {
            lp_fault(n, "OTG_FS: a write into a full TxFIFO (check DTXFSTSx first, RM0090 34.17.6)");
        } else {
            fifo_push(&o->tx[f], value); /* whole words, whatever the access size */
        }
        update_irq(n);
        return;
    }
    uint32_t v = lp_merge_write(0, offset, size, value);
    if (reg >= 0x900u && reg < 0x900u + 0x20u * LP_OTG_EPS) {
        unsigned x = (reg - 0x900u) / 0x20u;
        lp_otg_ep *e = &o->in[x];
        switch (reg & 0x1Fu) {
        case 0x00: in_ctl_write(n, x, v); break;
        case 0x08: e->intr &= ~(v & (INT_XFRC | INT_EPDISD | 0x8u | 0x10u | 0x20u | INT_INEPNE)); break;
        case 0x10: e->tsiz = v & (x == 0u ? (0x7Fu | (3u << 19)) : 0x7FFFFFFFu); break;
        default: break;
        }
        update_irq(n);
        return;
    }
    if (reg >= 0xB00u && reg < 0xB00u + 0x20u * LP_OTG_EPS) {
        unsigned x = (reg - 0xB00u) / 0x20u;
        lp_otg_ep *e = &o->out[x];
        switch (reg & 0x1Fu) {
        case 0x00: out_ctl_write(n, x, v); break;
        case 0x08: e->intr &= ~(v & 0x7Bu); break; /* XFRC, EPDISD, STUP, OTEPDIS, B2BSTUP */
        case 0x10: e->tsiz = v & (x == 0u ? (0x7Fu | (1u << 19) | (3u << 29)) : 0x7FFFFFFFu); break;
        default: break;
        }
        update_irq(n);
        return;
    }
    switch (reg) {
    case 0x000: o->gotgctl = v & 0x00000F03u; break;
    case 0x008: o->gahbcfg = v & 0x181u; break;
    case 0x00C: o->gusbcfg = v & 0xE0003F47u; break;
    case 0x010:
        if (v & GRST_CSRST) {
            reset_core(o, 1);
        }
        if (v & GRST_RXFFLSH) {
            fifo_clear(&o->rx);
            o->rx_data_left = 0;
        }
        if (v & GRST_TXFFLSH) {
            flush_tx(o, (v >> 6) & 0x1Fu);
        }
        break;
    case 0x014: o->gintsts &= ~(v & GINT_RC_W1); break;
    case 0x018: o->gintmsk = v; break;
    case 0x024: o->grxfsiz = v & 0xFFFFu; break;
    case 0x028: o->dieptxf0 = v; break;
    case 0x038: o->gccfg = v & 0x003D0000u; break;
    case 0x03C: o->cid = v; break;
    case 0x100: o->hptxfsiz = v; break;
    case 0x104: case 0x108: case 0x10C: o->dieptxf[(reg - 0x104u) / 4u] = v; break;
    case 0x800: {
        o->dcfg = v & 0x1FF7u;
        o->address_pending = ((o->dcfg >> 4) & 0x7Fu) != o->address;
        break;
    }
    case 0x804:
        o->dctl = (o->dctl & (DCTL_GINSTS | DCTL_GONSTS)) | (v & DCTL_STORED);
        if (v & DCTL_SGINAK) {
            o->dctl |= DCTL_GINSTS;
        }
        if (v & DCTL_CGINAK) {
            o->dctl &= ~DCTL_GINSTS;
        }
        if (v & DCTL_SGONAK) {
            o->dctl |= DCTL_GONSTS;
        }
        if (v & DCTL_CGONAK) {
            o->dctl &= ~DCTL_GONSTS;
        }
        break;
    case 0x810: o->diepmsk = v & 0x7Bu; break;
    case 0x814: o->doepmsk = v & 0x5Bu; break;
    case 0x81C: o->daintmsk = v; break;
    case 0x828: o->dvbusdis = v & 0xFFFFu; break;
    case 0x82C: o->dvbuspulse = v & 0xFFFu; break;
    case 0x834: o->diepempmsk = v & 0xFFFFu; break;
    case 0xE00: o->pcgcctl = v & 0x13u; break;
    default: break;
    }
    update_irq(n);
}

void lp_otg_advance(lp_native *n, uint64_t t) { (void)n, (void)t; } /* nothing happens by itself */

/* ---- the host side */

void lp_otg_connect(lp_native *n) { otg(n)->present = 1; }

int lp_otg_attached(lp_native *n)
{
    lp_otg_fs *o = otg(n);
    int on = o->present && (o->gccfg & GCC_PWRDWN) && !(o->dctl & DCTL_SDIS) && !(o->gusbcfg & GUSB_FHMOD) &&
             !(o->pcgcctl & PCG_STOPPED) && (o->gccfg & GCC_NOVBUSSENS);
    if (!on) {
        o->bus_reset_seen = 0; /* off the bus: the host sees a new device when it comes back */
    }
    return on;
}

void lp_otg_bus_reset(lp_native *n, int ended)
{
    lp_otg_fs *o = otg(n);
    if (!lp_otg_attached(n)) {
        return;
    }
    if (!ended) {
        o->gintsts |= GINT_USBRST;
        o->address = o->address_pending = 0;
        o->bus_reset_seen = 1;
        for (unsigned x = 0; x < LP_OTG_EPS; x++) {
            o->in[x].toggle = o->out[x].toggle = 0;
            show_toggle(&o->in[x], x);
            show_toggle(&o->out[x], x);
        }
    } else {
        o->gintsts |= GINT_ENUMDNE;
        o->dsts = (o->dsts & ~6u) | (3u << 1); /* ENUMSPD: full speed (48 MHz PHY clock) */
    }
    update_irq(n);
}

static int answering(lp_native *n, uint32_t address)
{
    lp_otg_fs *o = otg(n);
    return lp_otg_attached(n) && o->bus_reset_seen && address == o->address && fifo_ram_ok(n);
}

static uint32_t status_word(unsigned x, uint32_t count, uint32_t pid, uint32_t kind)
{
    return x | (count << 4) | ((pid ? 2u : 0u) << 15) | (kind << 17);
}

int lp_otg_setup(lp_native *n, uint32_t address, const uint8_t *setup)
{
    lp_otg_fs *o = otg(n);
    if (!answering(n, address)) {
        return -2;
    }
    if (fifo_room(&o->rx, rx_capacity(o)) < 4u) {
        return -2; /* no room: the SETUP is lost, the host times out and retries */
    }
    uint32_t w[2];
    memcpy(w, setup, 8);
    fifo_push(&o->rx, status_word(0, 8, 0, PKT_SETUP_DATA));
    fifo_push(&o->rx, w[0]);
    fifo_push(&o->rx, w[1]);
    fifo_push(&o->rx, status_word(0, 0, 0, PKT_SETUP_DONE));
    uint32_t stupcnt = (o->out[0].tsiz >> 29) & 3u;
    if (stupcnt > 0u) {
        o->out[0].tsiz = (o->out[0].tsiz & ~(3u << 29)) | ((stupcnt - 1u) << 29);
    }
    o->in[0].ctl = (o->in[0].ctl & ~CTL_STALL) | CTL_NAKSTS;
    o->out[0].ctl = (o->out[0].ctl & ~CTL_STALL) | CTL_NAKSTS;
    o->in[0].toggle = o->out[0].toggle = 1;
    o->setups++;
    update_irq(n);
    return 0;
}

int lp_otg_out(lp_native *n, uint32_t address, uint32_t x, int pid, const uint8_t *data, uint32_t len)
{
    lp_otg_fs *o = otg(n);
    if (!answering(n, address) || x >= LP_OTG_EPS) {
        return -2;
    }
    lp_otg_ep *e = &o->out[x];
    uint32_t mps = mps_of(o, 0, x);
    if (!(e->ctl & CTL_USBAEP) || len > mps) {
        return -2;
    }
    if (e->ctl & CTL_STALL) {
        o->stalls++;
        return -1;
    }
    uint32_t pktcnt = (e->tsiz >> 19) & (x == 0u ? 1u : 0x3FFu), xfrsiz = e->tsiz & (x == 0u ? 0x7Fu : 0x7FFFFu);
    if (!(e->ctl & CTL_EPENA) || (e->ctl & CTL_NAKSTS) || (o->dctl & DCTL_GONSTS) || pktcnt == 0u) {
        o->naks++;
        return 1;
    }
    if (pid >= 0 && (uint32_t)pid != e->toggle) {
        o->toggle_mismatches++;
        return 2; /* ACKed, and dropped as the repeat of a packet already taken */
    }
    uint32_t words = (len + 3u) / 4u;
    int last = pktcnt == 1u || len < mps;
    if (fifo_room(&o->rx, rx_capacity(o)) < 1u + words + (last ? 1u : 0u)) {
        o->naks++;
        return 1;
    }
    fifo_push(&o->rx, status_word(x, len, e->toggle, PKT_OUT_DATA));
    for (uint32_t w = 0; w < words; w++) {
        uint32_t word = 0;
        uint32_t k = len - 4u * w < 4u ? len - 4u * w : 4u;
        memcpy(&word, data + 4u * w, k);
        fifo_push(&o->rx, word);
    }
    e->toggle ^= 1u;
    show_toggle(e, x);
    xfrsiz = len < xfrsiz ? xfrsiz - len : 0u;
    pktcnt--;
    uint32_t cnt_mask = x == 0u ? 1u : 0x3FFu, size_mask = x == 0u ? 0x7Fu : 0x7FFFFu;
    e->tsiz = (e->tsiz & ~((cnt_mask << 19) | size_mask)) | (pktcnt << 19) | xfrsiz;
    if (last) {
        fifo_push(&o->rx, status_word(x, 0, 0, PKT_OUT_DONE));
        e->ctl = (e->ctl & ~CTL_EPENA) | CTL_NAKSTS;
    }
    o->out_packets++;
    update_irq(n);
    return 0;
}

int lp_otg_in(lp_native *n, uint32_t address, uint32_t x, uint8_t *buf, uint32_t cap, uint32_t *len, int *pid)
{
    lp_otg_fs *o = otg(n);
    *len = 0;
    *pid = 0;
    if (!answering(n, address) || x >= LP_OTG_EPS) {
        return -2;
    }
    lp_otg_ep *e = &o->in[x];
    if (!(e->ctl & CTL_USBAEP)) {
        return -2;
    }
    if (e->ctl & CTL_STALL) {
        o->stalls++;
        return -1;
    }
    uint32_t cnt_mask = x == 0u ? 3u : 0x3FFu, size_mask = x == 0u ? 0x7Fu : 0x7FFFFu;
    uint32_t pktcnt = (e->tsiz >> 19) & cnt_mask, xfrsiz = e->tsiz & size_mask;
    int f = tx_fifo_of(o, x);
    if (!(e->ctl & CTL_EPENA) || (e->ctl & CTL_NAKSTS) || (o->dctl & DCTL_GINSTS) || pktcnt == 0u || f < 0) {
        o->naks++;
        return 1;
    }
    uint32_t mps = mps_of(o, 1, x);
    uint32_t count = xfrsiz < mps ? xfrsiz : mps, words = (count + 3u) / 4u;
    if (o->tx[f].count < words) {
        o->naks++;
        return 1; /* the packet is not all in the FIFO yet */
    }
    if (cap < count) {
        return -2;
    }
    for (uint32_t w = 0; w < words; w++) {
        uint32_t word = fifo_pop(&o->tx[f]);
        uint32_t k = count - 4u * w < 4u ? count - 4u * w : 4u;
        memcpy(buf + 4u * w, &word, k);
    }
    *len = count;
    *pid = (int)e->toggle;
    e->toggle ^= 1u;
    show_toggle(e, x);
    pktcnt--;
    e->tsiz = (e->tsiz & ~((cnt_mask << 19) | size_mask)) | (pktcnt << 19) | (xfrsiz - count);
    if (pktcnt == 0u) {
        e->ctl &= ~CTL_EPENA;
        e->intr |= INT_XFRC;
    }
    if (x == 0u && count == 0u && o->address_pending) {
        o->address = (o->dcfg >> 4) & 0x7Fu; /* the status stage of SET_ADDRESS is over */
        o->address_pending = 0;
    }
    o->in_packets++;
    update_irq(n);
    return 0;
}

uint32_t lp_otg_address(lp_native *n) { return otg(n)->address; }
uint64_t lp_otg_generation(lp_native *n) { return otg(n)->generation; }

uint64_t lp_otg_counter(lp_native *n, int which)
{
    const lp_otg_fs *o = otg(n);
    switch (which) {
    case 0: return o->naks;
    case 1: return o->stalls;
    case 2: return o->setups;
    case 3: return o->out_packets;
    case 4: return o->in_packets;
    case 5: return o->toggle_mismatches;
    case 6: return o->rx_underflows;
    case 7: return o->rx.count;
    default: return 0;
    }
}
