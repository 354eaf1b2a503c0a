/* The USB device controller of the STM32F405/407: the OTG_FS core (a Synopsys OTG core) in device
 * mode, at register level after RM0090 (Rev 19) chapter 34, as lp_usb_dcd.h's driver for the
 * portable USB core (firmware/src/usb). Section numbers below are RM0090's.
 *
 * Endpoints. OTG_FS has EP0 and three IN and three OUT endpoints (34.2). CDC-ACM needs two IN
 * endpoints (notification and data), the vendor interface one, HID one: four, one too many. This
 * board therefore builds the core with LP_USB_WITH_VENDOR=0 (firmware.mk): CDC on EP1 IN
 * (notification) and EP2 IN/OUT (data), HID on EP3 IN/OUT; the vendor bulk interface (WinUSB) and
 * the BOS are not there. That configuration is tested on the host port too (firmware/tests/usb.cmake,
 * the cdc_hid build). Each IN endpoint x has TxFIFO x.
 *
 * Pins and clock. PA11 = OTG_FS_DM, PA12 = OTG_FS_DP, alternate function 10 (datasheet table 9).
 * The core's 48 MHz comes from the main PLL's Q output: clock.c's VCO is 336 MHz (8 MHz / M 8 x
 * N 336), Q = 7 gives exactly 48 MHz. USB full speed allows 48 MHz +-0.25 % (USB 2.0 7.1.11): only
 * the crystal is that good, so USB starts only when the PLL runs from the HSE (the HSI's +-1 %
 * would make a device that enumerates on some hosts and not on others), and not at all under QEMU,
 * which has no OTG_FS (clock.c's LP_CLOCK_EMULATED).
 *
 * VBUS. PA9 would be OTG_FS_VBUS, but PA9 is USART1_TX here, so VBUS sensing is off: NOVBUSSENS
 * in GCCFG (34.16.2), the B-session taken as valid, and the DP pull-up on as soon as SDIS is clear.
 * A self-powered board whose pull-up stays on without VBUS back-drives D+ into an unpowered host
 * port, which USB 2.0 7.1.5.1 forbids; a board revision that must comply routes VBUS (divided) to
 * a free GPIO and sets DCTL.SDIS from it. Unproven on silicon, like the rest of the port.
 *
 * FIFOs (34.11, 320 words of data FIFO RAM in all): RxFIFO RX_WORDS = 256 (the minimum of 34.11.1,
 * (5 x 1 control endpoint + 8) + (64 / 4 + 1) + 2 x 4 OUT endpoints + 1 = 39 words, leaves room for
 * about 15 queued 64-byte packets while the main loop is busy), then each IN endpoint's TxFIFO of
 * 16 words, the minimum depth, which holds the one packet the core arms at a time (lp_usb_dcd.h):
 * 256 + 4 x 16 = 320.
 *
 * Context. lp_usb_dcd.h wants every event from one context: the core's interrupt only wakes the
 * main loop (lp_stm32_otg_fs_irq masks its NVIC line and sets lp_stm32_usb_attention); the main loop
 * then calls lp_stm32_usb_poll, which reads GINTSTS, delivers the events, and unmasks the line. Between polls the
 * hardware keeps going: SETUPs are ACKed, everything else NAKs until the core arms it.
 *
 * Events, one at a time in the order the core saw them: each pass pops at most one RxFIFO entry
 * (34.17.6 "Packet read from the RxFIFO": GRXSTSP, then BCNT bytes as whole words), and then takes
 * the endpoint interrupts that popping raised: DOEPINTx.XFRC after an "OUT transfer completed"
 * entry, DOEPINT0.STUP after "SETUP transaction completed" (whose 8 bytes came in the entry before);
 * IN completions (DIEPINTx.XFRC) as they come. A packet is handed to the core at XFRC, when the
 * hardware has disabled the endpoint (it NAKs from then on, lp_usb_dcd.h's "after it the endpoint
 * NAKs until asked again"). The driver keeps its own record of what the core armed and drops
 * completions of anything not armed (a host that breaks the protocol must not assert the core). */
#include <stddef.h>
#include <string.h>

#ifdef LP_STM32_BOOTLOADER
#include "lp_boot.h"
#else
#include "lp_core.h"
#include "lp_layout.h"
#endif
#include "lp_port.h"
#include "lp_usb.h"
#include "lp_usb_config.h"
#include "lp_usb_dcd.h"
#include "lp_usb_spec.h"
#include "stm32f4_port.h"
#include "stm32f4_regs.h"
#include "usb_otg_fs_regs.h"

_Static_assert(offsetof(otg_fs_global_regs, GCCFG) == 0x38 && offsetof(otg_fs_global_regs, CID) == 0x3C &&
                   offsetof(otg_fs_global_regs, DIEPTXF) == 0x104,
               "OTG_FS global register map (34.16.1)");
_Static_assert(offsetof(otg_fs_device_regs, DAINTMSK) == 0x1C && offsetof(otg_fs_device_regs, DIEPEMPMSK) == 0x34,
               "OTG_FS device register map (34.16.1)");
_Static_assert(offsetof(otg_fs_ep_regs, TSIZ) == 0x10 && offsetof(otg_fs_ep_regs, TXFSTS) == 0x18 &&
                   sizeof(otg_fs_ep_regs) == 0x20,
               "OTG_FS endpoint register block (34.16.1)");
_Static_assert(LP_USB_MAX_EPNUM < OTG_FS_ENDPOINTS,
               "OTG_FS has endpoints 0..3: build the USB core with LP_USB_WITH_VENDOR=0 (lp_usb_config.h)");
_Static_assert(LP_USB_EP0_SIZE == 64u && LP_USB_PACKET == 64u, "one 64-byte packet per TxFIFO");

#define RX_WORDS 256u
#define TX_WORDS 16u
_Static_assert(RX_WORDS + OTG_FS_ENDPOINTS * TX_WORDS <= OTG_FS_FIFO_WORDS, "FIFO RAM is 320 words (34.11)");

/* GUSBCFG.TRDT for an AHB clock of 32 MHz and more (34.16.2, the TRDT table): HCLK is 168 MHz. */
#define TRDT_FS_FAST_AHB 6u
/* Loop passes a wait on the core may take (each a register read, tens of ns at 168 MHz): the
 * waits are for a few PHY or AHB clocks (soft reset, FIFO flush, NAK or disable taking effect). */
#define CORE_WAIT 200000u
/* Events handled per poll at most: the main loop's other work is never starved; whatever is left
 * keeps the interrupt line up, and the loop comes back at once (main.c does not sleep). */
#define EVENTS_PER_POLL 32u
#define PRIO_OTG_FS 0xF0u /* lowest: the handler only wakes the main loop */

volatile lp_stm32_usb_counters lp_stm32_usb;
volatile bool lp_stm32_usb_attention;
bool lp_stm32_usb_configured;

static struct {
    bool running;
    uint8_t setup[8];
    bool setup_read;                    /* the SETUP's 8 bytes came (SETUP data entry) */
    uint32_t out_buf[OTG_FS_ENDPOINTS][LP_USB_PACKET / 4u];
    uint16_t out_len[OTG_FS_ENDPOINTS]; /* bytes of the OUT data entry for the armed receive */
    uint16_t out_size[OTG_FS_ENDPOINTS]; /* wMaxPacketSize of an open OUT endpoint, 0: closed */
    uint16_t in_size[OTG_FS_ENDPOINTS];
    bool out_armed[OTG_FS_ENDPOINTS], in_armed[OTG_FS_ENDPOINTS];
} usb;

static bool wait_clear(volatile uint32_t *reg, uint32_t mask)
{
    for (uint32_t n = 0; n < CORE_WAIT; n++) {
        if ((*reg & mask) == 0u) {
            return true;
        }
    }
    lp_stm32_usb.timeouts++;
    return false;
}

static bool wait_set(volatile uint32_t *reg, uint32_t mask)
{
    for (uint32_t n = 0; n < CORE_WAIT; n++) {
        if ((*reg & mask) == mask) {
            return true;
        }
    }
    lp_stm32_usb.timeouts++;
    return false;
}

/* GRSTCTL: flush TxFIFO `fifo` (0x10: all of them), 34.16.2; the AHB must be idle first. */
static void flush_tx(uint32_t fifo)
{
    (void)wait_set(&OTG_FS->GRSTCTL, OTG_GRSTCTL_AHBIDL);
    OTG_FS->GRSTCTL = OTG_GRSTCTL_TXFFLSH | (fifo << OTG_GRSTCTL_TXFNUM_SHIFT);
    (void)wait_clear(&OTG_FS->GRSTCTL, OTG_GRSTCTL_TXFFLSH);
}

static void flush_rx(void)
{
    (void)wait_set(&OTG_FS->GRSTCTL, OTG_GRSTCTL_AHBIDL);
    OTG_FS->GRSTCTL = OTG_GRSTCTL_RXFFLSH;
    (void)wait_clear(&OTG_FS->GRSTCTL, OTG_GRSTCTL_RXFFLSH);
}

/* 34.17.6 "Transfer stop" for IN: NAK, disable, wait for EPDISD, flush its TxFIFO. What was armed
 * is gone; STALL, when given, is set with the disable (34.17.6 "Stalling non-isochronous IN
 * endpoints": it takes precedence over NAK). */
static void stop_in(unsigned x, uint32_t stall)
{
    otg_fs_ep_regs *e = OTG_FS_IN(x);
    if (e->CTL & OTG_EPCTL_EPENA) {
        e->CTL |= OTG_EPCTL_SNAK | stall;
        (void)wait_set(&e->INT, OTG_DIEPINT_INEPNE);
        e->CTL |= OTG_EPCTL_EPDIS | OTG_EPCTL_SNAK | stall;
        (void)wait_set(&e->INT, OTG_EPINT_EPDISD);
        e->INT = OTG_EPINT_EPDISD | OTG_DIEPINT_INEPNE;
    } else {
        e->CTL |= OTG_EPCTL_SNAK | stall;
        e->INT = OTG_DIEPINT_INEPNE;
    }
    flush_tx(x);
    usb.in_armed[x] = false;
}

/* 34.17.6 "Disabling an OUT endpoint" / "Stalling non-isochronous OUT endpoints": in the global
 * OUT NAK mode (DCTL.SGONAK, GINTSTS.GONAKEFF), EPDIS with SNAK or STALL, wait for EPDISD, leave
 * the global NAK. EP0 OUT cannot be disabled (DOEPCTL0.EPDIS is read-only): it only NAKs/STALLs. */
static void stop_out(unsigned x, uint32_t stall)
{
    otg_fs_ep_regs *e = OTG_FS_OUT(x);
    if (x != 0u && (e->CTL & OTG_EPCTL_EPENA)) {
        OTG_FS_DEVICE->DCTL |= OTG_DCTL_SGONAK;
        (void)wait_set(&OTG_FS->GINTSTS, OTG_GINT_GONAKEFF);
        e->CTL |= OTG_EPCTL_EPDIS | (stall ? stall : OTG_EPCTL_SNAK);
        (void)wait_set(&e->INT, OTG_EPINT_EPDISD);
        e->INT = OTG_EPINT_EPDISD;
        OTG_FS_DEVICE->DCTL |= OTG_DCTL_CGONAK;
    } else {
        e->CTL |= stall ? stall : OTG_EPCTL_SNAK;
    }
    usb.out_armed[x] = false;
}

/* ---- the driver's side of lp_usb_dcd.h ---- */

void lp_dcd_set_address(uint8_t address)
{
    /* 34.17.5 "Endpoint initialization on SetAddress command": DCFG.DAD now; the core keeps
     * answering on address 0 until the status stage has completed (lp_usb_dcd.h). */
    OTG_FS_DEVICE->DCFG = (OTG_FS_DEVICE->DCFG & ~OTG_DCFG_DAD_MASK) | ((uint32_t)(address & 0x7Fu) << OTG_DCFG_DAD_SHIFT);
}

/* 34.17.5 "Endpoint activation": MPSIZ, the type, USBAEP, DATA0 (SD0PID), its TxFIFO, NAKing;
 * then the endpoint's DAINTMSK bit. */
void lp_dcd_ep_open(uint8_t ep_addr, uint8_t type, uint16_t max_packet)
{
    const unsigned x = ep_addr & 0x0Fu;
    if (x == 0u || x >= OTG_FS_ENDPOINTS || max_packet > LP_USB_PACKET) {
        lp_stm32_usb.refused++;
        return;
    }
    const uint32_t ctl = (max_packet & OTG_EPCTL_MPSIZ_MASK) | OTG_EPCTL_USBAEP | OTG_EPCTL_SD0PID |
                         OTG_EPCTL_SNAK |
                         (type == LP_USB_EP_INTERRUPT ? OTG_EPCTL_EPTYP_INTERRUPT : OTG_EPCTL_EPTYP_BULK);
    if (ep_addr & 0x80u) {
        OTG_FS_IN(x)->CTL = ctl | ((uint32_t)x << OTG_EPCTL_TXFNUM_SHIFT);
        flush_tx(x);
        usb.in_size[x] = max_packet;
        usb.in_armed[x] = false;
        OTG_FS_DEVICE->DAINTMSK |= OTG_DAINT_IN(x);
    } else {
        OTG_FS_OUT(x)->CTL = ctl;
        usb.out_size[x] = max_packet;
        usb.out_armed[x] = false;
        OTG_FS_DEVICE->DAINTMSK |= OTG_DAINT_OUT(x);
    }
}

/* 34.17.5 "Endpoint deactivation": stopped, USBAEP cleared; the host then gets no handshake. */
void lp_dcd_ep_close(uint8_t ep_addr)
{
    const unsigned x = ep_addr & 0x0Fu;
    if (x == 0u || x >= OTG_FS_ENDPOINTS) {
        return;
    }
    if (ep_addr & 0x80u) {
        stop_in(x, 0);
        OTG_FS_IN(x)->CTL &= ~(OTG_EPCTL_USBAEP | OTG_EPCTL_STALL);
        OTG_FS_DEVICE->DAINTMSK &= ~OTG_DAINT_IN(x);
        usb.in_size[x] = 0;
    } else {
        stop_out(x, 0);
        OTG_FS_OUT(x)->CTL &= ~(OTG_EPCTL_USBAEP | OTG_EPCTL_STALL);
        OTG_FS_DEVICE->DAINTMSK &= ~OTG_DAINT_OUT(x);
        usb.out_size[x] = 0;
    }
}

void lp_dcd_ep_stall(uint8_t ep_addr)
{
    const unsigned x = ep_addr & 0x0Fu;
    if (x >= OTG_FS_ENDPOINTS) {
        return;
    }
    if (ep_addr & 0x80u) {
        stop_in(x, OTG_EPCTL_STALL);
    } else {
        stop_out(x, OTG_EPCTL_STALL);
    }
}

/* STALL cleared and the data toggle back to DATA0 (SD0PID: interrupt and bulk endpoints). */
void lp_dcd_ep_clear_stall(uint8_t ep_addr)
{
    const unsigned x = ep_addr & 0x0Fu;
    if (x == 0u || x >= OTG_FS_ENDPOINTS) {
        return;
    }
    otg_fs_ep_regs *e = (ep_addr & 0x80u) ? OTG_FS_IN(x) : OTG_FS_OUT(x);
    e->CTL = (e->CTL & ~OTG_EPCTL_STALL) | OTG_EPCTL_SD0PID;
}

/* Both directions of EP0 STALL until the next SETUP, which the core clears them on (DIEPCTL0 and
 * DOEPCTL0 STALL, 34.16.4: "the core clears it when a SETUP token is received"). */
void lp_dcd_ep0_stall(void)
{
    OTG_FS_IN(0)->CTL |= OTG_EPCTL_STALL;
    OTG_FS_OUT(0)->CTL |= OTG_EPCTL_STALL;
}

/* 34.17.6 "IN data transfers": DIEPTSIZ (one packet of len bytes), EPENA and CNAK, then the
 * packet into the endpoint's TxFIFO through its DFIFO window, as whole words (the last one padded:
 * the core sends XFRSIZ bytes). */
void lp_dcd_ep_write(uint8_t ep_addr, const uint8_t *data, uint16_t len)
{
    const unsigned x = ep_addr & 0x0Fu;
    const uint16_t size = x == 0u ? LP_USB_EP0_SIZE : usb.in_size[x];
    if (!(ep_addr & 0x80u) || x >= OTG_FS_ENDPOINTS || size == 0u || len > size || usb.in_armed[x]) {
        lp_stm32_usb.refused++;
        return;
    }
    otg_fs_ep_regs *e = OTG_FS_IN(x);
    e->TSIZ = OTG_TSIZ_PKTCNT_1 | len;
    e->CTL |= OTG_EPCTL_EPENA | OTG_EPCTL_CNAK;
    const unsigned words = (len + 3u) / 4u;
    if (words > 0u && OTG_DTXFSTS_INEPTFSAV(e->TXFSTS) < words) {
        lp_stm32_usb.timeouts++; /* cannot happen: one packet at a time in a FIFO of one packet */
    }
    for (unsigned w = 0; w < words; w++) {
        uint32_t word = 0;
        unsigned n = len - 4u * w < 4u ? len - 4u * w : 4u;
        memcpy(&word, data + 4u * w, n); /* little-endian: the first byte goes first (34.11) */
        OTG_FS_FIFO(x) = word;
    }
    usb.in_armed[x] = true;
}

/* 34.17.6 "OUT data transfers": DOEPTSIZ for one packet of the endpoint's size (EP0: and up to
 * three back-to-back SETUPs, STUPCNT), EPENA and CNAK. */
void lp_dcd_ep_receive(uint8_t ep_addr)
{
    const unsigned x = ep_addr & 0x0Fu;
    const uint16_t size = x == 0u ? LP_USB_EP0_SIZE : usb.out_size[x];
    if ((ep_addr & 0x80u) || x >= OTG_FS_ENDPOINTS || size == 0u) {
        lp_stm32_usb.refused++;
        return;
    }
    otg_fs_ep_regs *e = OTG_FS_OUT(x);
    e->TSIZ = OTG_TSIZ_PKTCNT_1 | size | (x == 0u ? OTG_DOEPTSIZ0_STUPCNT_3 : 0u);
    usb.out_len[x] = 0;
    usb.out_armed[x] = true;
    e->CTL |= OTG_EPCTL_EPENA | OTG_EPCTL_CNAK;
}

/* RM0090 39.1: the 96-bit unique ID at 0x1FFF7A10, in address order. */
void lp_usb_port_chip_uid(uint8_t uid[12])
{
    const volatile uint8_t *u = (const volatile uint8_t *)0x1FFF7A10u;
    for (unsigned i = 0; i < 12u; i++) {
        uid[i] = u[i];
    }
}

/* ---- events ---- */

/* 34.17.5 "Endpoint initialization on USB reset": NAK on every OUT endpoint, the data endpoints
 * stopped and deactivated, FIFOs flushed and sized, EP0's interrupts unmasked (DAINTMSK, DOEPMSK
 * STUP + XFRC, DIEPMSK XFRC), DOEPTSIZ0 ready for three back-to-back SETUPs, address 0. */
static void on_reset(void)
{
    lp_stm32_usb.resets++;
    for (unsigned x = 0; x < OTG_FS_ENDPOINTS; x++) {
        if (x != 0u) {
            stop_in(x, 0);
            stop_out(x, 0);
            OTG_FS_IN(x)->CTL &= ~(OTG_EPCTL_USBAEP | OTG_EPCTL_STALL);
            OTG_FS_OUT(x)->CTL &= ~(OTG_EPCTL_USBAEP | OTG_EPCTL_STALL);
        }
        OTG_FS_OUT(x)->CTL |= OTG_EPCTL_SNAK;
        OTG_FS_IN(x)->INT = 0xFFu;
        OTG_FS_OUT(x)->INT = 0xFFu;
        usb.in_size[x] = usb.out_size[x] = 0;
        usb.in_armed[x] = usb.out_armed[x] = false;
    }
    OTG_FS_IN(0)->CTL &= ~OTG_EPCTL_STALL;
    OTG_FS_OUT(0)->CTL &= ~OTG_EPCTL_STALL;
    flush_tx(0x10u);
    flush_rx();
    OTG_FS->GRXFSIZ = RX_WORDS;
    OTG_FS->DIEPTXF0 = (TX_WORDS << 16) | RX_WORDS;
    for (unsigned x = 1; x < OTG_FS_ENDPOINTS; x++) {
        OTG_FS->DIEPTXF[x - 1u] = (TX_WORDS << 16) | (RX_WORDS + x * TX_WORDS);
    }
    OTG_FS_DEVICE->DAINTMSK = OTG_DAINT_IN(0) | OTG_DAINT_OUT(0);
    OTG_FS_DEVICE->DOEPMSK = OTG_EPINT_XFRC | OTG_DOEPINT_STUP;
    OTG_FS_DEVICE->DIEPMSK = OTG_EPINT_XFRC;
    OTG_FS_OUT(0)->TSIZ = OTG_DOEPTSIZ0_STUPCNT_3 | OTG_TSIZ_PKTCNT_1 | LP_USB_EP0_SIZE;
    OTG_FS_DEVICE->DCFG &= ~OTG_DCFG_DAD_MASK;
    usb.setup_read = false;
}

/* 34.17.5 "Endpoint initialization on enumeration completion": the speed is in DSTS (full speed,
 * the only one this PHY has), EP0's packet size in DIEPCTL0 (DOEPCTL0's follows it). Reset
 * signalling is over: the core's event. */
static void on_enumeration_done(void)
{
    OTG_FS_IN(0)->CTL = (OTG_FS_IN(0)->CTL & ~3u) | OTG_EPCTL0_MPSIZ_64;
    OTG_FS_DEVICE->DCTL |= OTG_DCTL_CGINAK;
    lp_usb_dcd_bus_reset();
}

/* One RxFIFO entry (34.17.6 "Packet read from the RxFIFO"): the status word from GRXSTSP, then
 * BCNT bytes as ceil(BCNT / 4) words from the FIFO window. */
static void pop_rx(void)
{
    const uint32_t status = OTG_FS->GRXSTSP;
    const unsigned x = OTG_GRXSTS_EPNUM(status), count = OTG_GRXSTS_BCNT(status);
    const unsigned words = (count + 3u) / 4u;
    const unsigned kind = OTG_GRXSTS_PKTSTS(status);
    uint32_t *to = NULL;
    unsigned room = 0; /* words kept */
    if (kind == OTG_PKTSTS_SETUP_DATA && x == 0u && count == 8u) {
        uint32_t s[2];
        s[0] = OTG_FS_FIFO(0);
        s[1] = OTG_FS_FIFO(0);
        memcpy(usb.setup, s, 8);
        usb.setup_read = true;
        return;
    }
    if (kind == OTG_PKTSTS_OUT_DATA && x < OTG_FS_ENDPOINTS && count <= LP_USB_PACKET) {
        to = usb.out_buf[x];
        room = words;
        usb.out_len[x] = (uint16_t)count;
    }
    for (unsigned w = 0; w < words; w++) {
        uint32_t word = OTG_FS_FIFO(0);
        if (w < room) {
            to[w] = word;
        }
    }
    if (kind == OTG_PKTSTS_OUT_DATA && to == NULL) {
        lp_stm32_usb.dropped++;
    }
}

/* A SETUP: whatever EP0 had armed is dropped (lp_usb_dcd.h), EP0 ready for the next ones, then
 * the core's event. */
static void on_setup(void)
{
    if (!usb.setup_read) {
        lp_stm32_usb.dropped++;
        return;
    }
    usb.setup_read = false;
    if (usb.in_armed[0]) {
        stop_in(0, 0);
    }
    usb.out_armed[0] = false;
    OTG_FS_OUT(0)->TSIZ = OTG_DOEPTSIZ0_STUPCNT_3 | OTG_TSIZ_PKTCNT_1 | LP_USB_EP0_SIZE;
    lp_stm32_usb.setups++;
    lp_usb_dcd_setup(usb.setup);
}

static void on_out(unsigned x)
{
    const uint32_t flags = OTG_FS_OUT(x)->INT & OTG_FS_DEVICE->DOEPMSK;
    OTG_FS_OUT(x)->INT = flags;
    if (flags & OTG_EPINT_XFRC) {
        if (usb.out_armed[x]) {
            usb.out_armed[x] = false;
            lp_usb_dcd_out((uint8_t)x, (const uint8_t *)usb.out_buf[x], usb.out_len[x]);
        } else {
            lp_stm32_usb.dropped++; /* a packet nobody armed for (an endpoint stalled since) */
        }
    }
    if (flags & OTG_DOEPINT_STUP) {
        on_setup();
    }
}

static void on_in(unsigned x)
{
    const uint32_t flags = OTG_FS_IN(x)->INT & OTG_FS_DEVICE->DIEPMSK;
    OTG_FS_IN(x)->INT = flags;
    if ((flags & OTG_EPINT_XFRC) && usb.in_armed[x]) {
        usb.in_armed[x] = false;
        lp_usb_dcd_in_done((uint8_t)(0x80u | x));
    }
}

void lp_stm32_usb_poll(void)
{
    /* Every event the driver takes raises the core's interrupt (GINTMSK), whose handler masks the
     * line and sets lp_stm32_usb_attention: main.c calls this only then, so the idle main loop, woken
     * by every scan slot, reads no OTG_FS register. */
    if (!usb.running) {
        return;
    }
    lp_stm32_usb_attention = false;
    for (unsigned pass = 0; pass < EVENTS_PER_POLL; pass++) {
        const uint32_t pending = OTG_FS->GINTSTS & OTG_FS->GINTMSK;
        if (pending == 0u) {
            break;
        }
        if (pending & OTG_GINT_USBRST) {
            OTG_FS->GINTSTS = OTG_GINT_USBRST;
            on_reset();
            continue;
        }
        if (pending & OTG_GINT_ENUMDNE) {
            OTG_FS->GINTSTS = OTG_GINT_ENUMDNE;
            on_enumeration_done();
            continue;
        }
        if (pending & OTG_GINT_RXFLVL) {
            pop_rx();
        }
        if (pending & (OTG_GINT_OEPINT | OTG_GINT_IEPINT | OTG_GINT_RXFLVL)) {
            const uint32_t daint = OTG_FS_DEVICE->DAINT & OTG_FS_DEVICE->DAINTMSK;
            /* data endpoints before EP0: their packets came before a SETUP still to be taken
             * (one entry per pass), and a SET_FEATURE(HALT) must not drop a packet already ACKed */
            for (unsigned x = OTG_FS_ENDPOINTS; x-- > 0u;) {
                if (daint & OTG_DAINT_OUT(x)) {
                    on_out(x);
                }
            }
            for (unsigned x = 0; x < OTG_FS_ENDPOINTS; x++) {
                if (daint & OTG_DAINT_IN(x)) {
                    on_in(x);
                }
            }
        }
    }
    lp_stm32_usb_configured = lp_usb_device_state() == LP_USB_CONFIGURED;
    lp_stm32_links_update();
    NVIC_ISER[IRQ_OTG_FS >> 5] = 1u << (IRQ_OTG_FS & 31u); /* still pending: the handler comes again */
}

void lp_stm32_otg_fs_irq(void)
{
    NVIC_ICER[IRQ_OTG_FS >> 5] = 1u << (IRQ_OTG_FS & 31u);
    lp_stm32_usb_attention = true;
}

/* 34.17.1 "Core initialization" and 34.17.3 "Device initialization". */
void lp_stm32_usb_init(void)
{
#ifdef LP_STM32_BOOTLOADER
    /* the bootloader's strings (protocol/SPEC.md section 6): "latpanel bootloader", no layout id
     * (it serves whatever image it is given), bcdDevice from LP_BOOT_VERSION */
    static const lp_usb_identity identity = {"latpanel bootloader", 0u, LP_USB_BCD_VERSION(LP_BOOT_VERSION)};
#else
    /* the strings: "latpanel <layout> <layout id>", bcdDevice from the firmware version */
    static const lp_usb_identity identity = LP_USB_LAYOUT_IDENTITY;
#endif
    memset(&usb, 0, sizeof usb);
    lp_stm32_usb_attention = lp_stm32_usb_configured = false;
    if (lp_stm32_clock.source != LP_CLOCK_PLL_HSE) {
        return; /* no 48 MHz within +-0.25 % (see the top), or no OTG_FS (QEMU) */
    }
    lp_usb_init(&identity);
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOA;
    RCC->AHB2ENR |= RCC_AHB2ENR_OTGFS;
    (void)RCC->AHB2ENR; /* the clock is on two cycles after the write (errata 2.1.13) */
    gpio_mode(GPIOA, 11, GPIO_AF, 10);
    gpio_mode(GPIOA, 12, GPIO_AF, 10);

    /* the core's soft reset, once the AHB master is idle (GRSTCTL.CSRST, AHBIDL) */
    if (!wait_set(&OTG_FS->GRSTCTL, OTG_GRSTCTL_AHBIDL)) {
        return;
    }
    OTG_FS->GRSTCTL = OTG_GRSTCTL_CSRST;
    if (!wait_clear(&OTG_FS->GRSTCTL, OTG_GRSTCTL_CSRST)) {
        return;
    }
    /* Device mode forced (FDMOD: the ID pin, PA10, is USART1_RX here); full-speed serial PHY;
     * TRDT for the AHB clock. The mode change takes up to 25 ms (GUSBCFG.FDMOD): wait for
     * GINTSTS.CMOD to read device (0), bounded. */
    OTG_FS->GUSBCFG = OTG_GUSBCFG_FDMOD | OTG_GUSBCFG_PHYSEL | (TRDT_FS_FAST_AHB << OTG_GUSBCFG_TRDT_SHIFT);
    const uint32_t t0 = lp_port_micros();
    while ((OTG_FS->GINTSTS & OTG_GINT_CMOD) && lp_port_micros() - t0 < 50000u) {
    }
    if (OTG_FS->GINTSTS & OTG_GINT_CMOD) {
        lp_stm32_usb.timeouts++;
        return;
    }
    OTG_FS_PCGCCTL = 0; /* PHY and AHB clocks running */
    /* 34.17.3: full speed, VBUS sensing off (see the top), the transceiver on */
    OTG_FS_DEVICE->DCFG = OTG_DCFG_DSPD_FS;
    OTG_FS->GCCFG = OTG_GCCFG_PWRDWN | OTG_GCCFG_NOVBUSSENS;
    OTG_FS->GRXFSIZ = RX_WORDS;
    OTG_FS->DIEPTXF0 = (TX_WORDS << 16) | RX_WORDS;
    for (unsigned x = 1; x < OTG_FS_ENDPOINTS; x++) {
        OTG_FS->DIEPTXF[x - 1u] = (TX_WORDS << 16) | (RX_WORDS + x * TX_WORDS);
    }
    flush_tx(0x10u);
    flush_rx();
    OTG_FS->GINTSTS = 0xFFFFFFFFu; /* rc_w1 flags */
    OTG_FS->GINTMSK = OTG_GINT_USBRST | OTG_GINT_ENUMDNE | OTG_GINT_RXFLVL | OTG_GINT_IEPINT | OTG_GINT_OEPINT;
    OTG_FS->GAHBCFG = OTG_GAHBCFG_GINTMSK;
    usb.running = true;
    nvic_enable(IRQ_OTG_FS, PRIO_OTG_FS);
    OTG_FS_DEVICE->DCTL &= ~OTG_DCTL_SDIS; /* soft connect: the DP pull-up on */
}
