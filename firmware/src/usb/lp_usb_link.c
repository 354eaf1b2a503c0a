/* The protocol byte stream over the three functions (protocol/SPEC.md section 6): CDC's and the
 * vendor interface's bulk pipes carry it raw, HID's interrupt pipes in 64-byte reports (a count
 * byte, the bytes, zero padding; lp_hid.c). One stream, one engine: every function feeds the same
 * receive slots and the replies share one transmit ring.
 *
 * Replies go out on the interface the host last sent on. *Why:* a host talks through one of them
 * (a tty, a WinUSB or libusb handle, a hidraw node or WebHID) and reads only that one; replies on
 * the others would wait for a reader that never comes, and copying them to every interface would
 * cost three times the IN bandwidth. So each read hands the engine the bytes of one interface,
 * and the replies the engine writes meanwhile belong to that interface.
 * When bytes arrive on another interface, the host has moved (one tool ended, another started):
 * the replies still queued for the old interface are dropped, and so are those to its bytes still
 * waiting, since nobody may read them, and holding them would block the new interface's replies
 * behind a reader that is gone. A host that uses two interfaces at once gets replies on whichever
 * sent last; that is not supported.
 *
 * Flow control. Receive: an OUT endpoint is armed (lp_dcd_ep_receive) only while a slot is free
 * for its packet, else it NAKs and the host retries: the engine's input is never overrun. Each
 * armed endpoint owns a free slot; and the endpoint of the interface replies go to is armed only
 * while every other interface could still get a slot, so that a host that moved to another
 * interface is heard even when the old one's bytes fill the slots (see above: they drain then).
 * Transmit: bytes leave the ring only when the host has taken the packet carrying them (so a
 * packet dropped by a halt goes out again after the clear), and lp_usb_link_read hands out no
 * bytes while the ring lacks room for the largest reply: the engine's replies are never cut,
 * the host sees NAKs on OUT instead. An IN endpoint with nothing to send NAKs. */
#include <assert.h>
#include <string.h>

#include "lp_hid.h"
#include "lp_usb_dcd.h"
#include "lp_usb_internal.h"
#include "lp_usb_spec.h"

_Static_assert(LP_USB_RX_SLOTS >= LP_USB_LINK_IFACES && LP_USB_RX_SLOTS <= 255u,
               "a slot for each armed OUT endpoint, and one to fill; counted in a byte");
_Static_assert(LP_USB_TX_RING >= LP_USB_TX_RESERVE + LP_USB_PACKET && LP_USB_TX_RING <= 65535u,
               "room for the largest reply and a packet in flight");

/* The stream endpoints of each interface (0: not built). */
static const struct {
    uint8_t out, in;
} chan[LP_USB_LINK_IFACES] = {
    [LP_USB_LINK_NONE] = {0, 0},
#if LP_USB_WITH_CDC
    [LP_USB_LINK_CDC] = {LP_USB_EPNUM_CDC, LP_USB_EP_IN(LP_USB_EPNUM_CDC)},
#endif
#if LP_USB_WITH_VENDOR
    [LP_USB_LINK_VENDOR] = {LP_USB_EPNUM_VENDOR, LP_USB_EP_IN(LP_USB_EPNUM_VENDOR)},
#endif
#if LP_USB_WITH_HID
    [LP_USB_LINK_HID] = {LP_USB_EPNUM_HID, LP_USB_EP_IN(LP_USB_EPNUM_HID)},
#endif
};

typedef struct {
    uint8_t data[LP_USB_PACKET];
    uint8_t len;   /* stream bytes */
    uint8_t iface; /* where they came from */
    bool brk;      /* the stream lost bytes after these (a bad HID report) */
} rx_slot;

static struct {
    rx_slot rx[LP_USB_RX_SLOTS];
    uint8_t rx_head, rx_count; /* oldest slot, slots in use */
    uint8_t rx_off;            /* bytes of the oldest slot already read */
    uint8_t rx_of[LP_USB_LINK_IFACES]; /* slots in use per interface */
    bool brk;                          /* lp_usb_link_take_break's answer */

    uint8_t tx[LP_USB_TX_RING];
    uint16_t tx_head, tx_len;

    uint8_t route; /* lp_usb_link_iface the replies go to */
    bool out_armed[LP_USB_LINK_IFACES];
    uint8_t armed_count;
    bool in_armed[LP_USB_LINK_IFACES];
    uint16_t in_consume[LP_USB_LINK_IFACES]; /* ring bytes the armed packet carries */
    bool zlp_due[LP_USB_LINK_IFACES];
} link;

void lp_usb_link_reset(void) { memset(&link, 0, sizeof link); }
lp_usb_link_iface lp_usb_link_route(void) { return (lp_usb_link_iface)link.route; }
bool lp_usb_link_take_break(void) { return link.brk; }

static bool configured(void) { return lp_usb_dev.state == LP_USB_CONFIGURED; }
static unsigned free_slots(void) { return LP_USB_RX_SLOTS - link.rx_count; }
/* Bytes from an interface other than the route's wait in the slots: the host has moved. */
static bool switching(void) { return link.route != LP_USB_LINK_NONE && link.rx_of[link.route] < link.rx_count; }

static uint8_t iface_of(uint8_t ep_addr)
{
    for (uint8_t i = 1; i < LP_USB_LINK_IFACES; i++) {
        if (chan[i].out != 0 && (chan[i].out == ep_addr || chan[i].in == ep_addr)) {
            return i;
        }
    }
    return LP_USB_LINK_NONE;
}

/* ---- receive ---- */

static bool out_armable(uint8_t i) { return chan[i].out != 0 && !link.out_armed[i] && !lp_usb_endpoint_halted(chan[i].out); }

static void arm_outs(void)
{
    if (!configured()) {
        return;
    }
    /* The other interfaces first; the route's last, leaving a slot for each of them that is not
     * armed yet. Invariant: free slots >= armed endpoints. */
    for (int pass = 0; pass < 2; pass++) {
        for (uint8_t i = 1; i < LP_USB_LINK_IFACES; i++) {
            bool is_route = i == link.route;
            if (is_route != (pass == 1) || !out_armable(i)) {
                continue;
            }
            unsigned need = link.armed_count + 1u;
            if (is_route) {
                for (uint8_t k = 1; k < LP_USB_LINK_IFACES; k++) {
                    need += k != i && out_armable(k);
                }
            }
            if (free_slots() >= need) {
                link.out_armed[i] = true;
                link.armed_count++;
                lp_dcd_ep_receive(chan[i].out);
            }
        }
    }
}

static void drop_tx(void)
{
    lp_usb_dev.counters.tx_dropped += link.tx_len;
    link.tx_len = 0;
    /* A packet armed now carries dropped bytes: when the host takes it, nothing is consumed. */
    memset(link.in_consume, 0, sizeof link.in_consume);
    memset(link.zlp_due, 0, sizeof link.zlp_due);
}

static void enqueue(uint8_t iface, const uint8_t *data, uint8_t len, bool brk)
{
    assert(link.rx_count < LP_USB_RX_SLOTS && "a packet came without a free slot");
    if (link.route != LP_USB_LINK_NONE && iface != link.route) {
        drop_tx(); /* the host has moved: the old interface's replies have no reader */
    }
    rx_slot *s = &link.rx[(link.rx_head + link.rx_count) % LP_USB_RX_SLOTS];
    if (len > 0) {
        memcpy(s->data, data, len);
    }
    s->len = len;
    s->iface = iface;
    s->brk = brk;
    link.rx_count++;
    link.rx_of[iface]++;
    lp_usb_dev.counters.rx_bytes += len;
}

/* SPEC section 6: a count over 63 is a framing error; so is a report shorter than its count says
 * (the bytes it claims were never sent). Either drops the partial packet (a break); count 0 is a
 * keep-alive and carries nothing. */
static void hid_packet(const uint8_t *data, uint16_t len)
{
    if (len == 0) {
        return;
    }
    uint8_t report[LP_HID_REPORT_SIZE] = {0};
    memcpy(report, data, len);
    const uint8_t *bytes;
    size_t count;
    if (lp_hid_unpack(report, &bytes, &count) != LP_OK || count + 1u > len) {
        lp_usb_dev.counters.hid_framing++;
        enqueue(LP_USB_LINK_HID, NULL, 0, true);
    } else if (count > 0) {
        enqueue(LP_USB_LINK_HID, bytes, (uint8_t)count, false);
    }
}

void lp_usb_link_out(uint8_t ep_addr, const uint8_t *data, uint16_t len)
{
    uint8_t i = iface_of(ep_addr);
    assert(i != LP_USB_LINK_NONE && link.out_armed[i] && len <= LP_USB_PACKET && "OUT the core did not arm");
    link.out_armed[i] = false;
    link.armed_count--;
    lp_usb_dev.counters.rx_packets++;
    if (i == LP_USB_LINK_HID) {
        hid_packet(data, len);
    } else if (len > 0) {
        enqueue(i, data, (uint8_t)len, false);
    }
    arm_outs();
}

bool lp_usb_link_hid_report(const uint8_t *data, uint16_t len)
{
    assert(len <= LP_HID_REPORT_SIZE);
    if (!configured() || free_slots() < link.armed_count + 1u) {
        return false; /* the free slots are promised to the armed endpoints */
    }
    lp_usb_dev.counters.rx_packets++;
    hid_packet(data, len);
    return true;
}

/* ---- transmit ---- */

static uint16_t peek(uint8_t *out, uint16_t max)
{
    uint16_t n = link.tx_len < max ? link.tx_len : max;
    for (uint16_t k = 0; k < n; k++) {
        out[k] = link.tx[(link.tx_head + k) % LP_USB_TX_RING];
    }
    return n;
}

static void kick_in(uint8_t i)
{
    if (i == LP_USB_LINK_NONE || !configured() || link.in_armed[i] || lp_usb_endpoint_halted(chan[i].in)) {
        return;
    }
    uint8_t packet[LP_USB_PACKET];
    uint16_t n, consume;
    if (i == LP_USB_LINK_HID) {
        if (link.tx_len == 0) {
            return; /* NAK: no report is a keep-alive worth sending */
        }
        uint8_t bytes[LP_HID_MAX_DATA];
        consume = peek(bytes, sizeof bytes);
        (void)lp_hid_pack(packet, bytes, consume);
        n = LP_HID_REPORT_SIZE;
    } else if (link.tx_len == 0) {
        if (!link.zlp_due[i]) {
            return; /* NAK */
        }
        /* The bytes so far ended with a full packet: a zero-length one ends the host's transfer
         * (USB 2.0 5.8.3), or a read larger than what came would wait for more. */
        link.zlp_due[i] = false;
        n = consume = 0;
    } else {
        n = consume = peek(packet, sizeof packet);
    }
    link.in_armed[i] = true;
    link.in_consume[i] = consume;
    lp_dcd_ep_write(chan[i].in, packet, n);
}

void lp_usb_link_in_done(uint8_t ep_addr)
{
    uint8_t i = iface_of(ep_addr);
    if (i == LP_USB_LINK_NONE) {
        assert(0 && "IN completion on an endpoint the link never arms");
        return;
    }
    assert(link.in_armed[i] && "IN completion without a packet armed");
    uint16_t c = link.in_consume[i];
    assert(c <= link.tx_len);
    link.in_armed[i] = false;
    link.in_consume[i] = 0;
    link.tx_head = (uint16_t)((link.tx_head + c) % LP_USB_TX_RING);
    link.tx_len = (uint16_t)(link.tx_len - c);
    lp_usb_dev.counters.tx_bytes += c;
    if (i != LP_USB_LINK_HID && c == LP_USB_PACKET && link.tx_len == 0) {
        link.zlp_due[i] = true;
    }
    if (i == link.route) {
        kick_in(i);
    }
}

void lp_usb_link_halt_changed(uint8_t ep_addr, bool halted)
{
    uint8_t i = iface_of(ep_addr);
    if (i == LP_USB_LINK_NONE) {
        return; /* CDC's notification endpoint: nothing is ever sent on it */
    }
    if (ep_addr & LP_USB_DIR_IN) {
        if (halted && link.in_armed[i]) {
            /* The driver dropped the packet; its bytes are still in the ring, for after the clear. */
            link.in_armed[i] = false;
            link.in_consume[i] = 0;
        }
        if (!halted && i == link.route) {
            kick_in(i);
        }
        return;
    }
    if (halted && link.out_armed[i]) {
        link.out_armed[i] = false; /* the driver dropped the receive */
        link.armed_count--;
    }
    arm_outs();
}

bool lp_usb_link_tx_done(void)
{
    return !configured() || (link.tx_len == 0 && !link.in_armed[link.route] && !link.zlp_due[link.route]);
}

void lp_usb_link_start(void)
{
    lp_usb_link_reset();
    arm_outs();
}

/* ---- the engine's side ---- */

static void set_route(uint8_t i)
{
    if (link.route != LP_USB_LINK_NONE) {
        drop_tx();
        lp_usb_dev.counters.route_changes++;
    }
    link.route = i;
    kick_in(i); /* bytes written before the first host bytes */
    arm_outs(); /* the slots reserved for the other interfaces changed */
}

size_t lp_usb_link_read(uint8_t *buf, size_t max)
{
    assert(buf != NULL || max == 0);
    link.brk = false;
    size_t n = 0;
    bool popped = false;
    while (n < max && link.rx_count > 0) {
        rx_slot *s = &link.rx[link.rx_head];
        if (s->iface != link.route) {
            if (n > 0) {
                break; /* one interface per read: the replies to these bytes go to it */
            }
            set_route(s->iface);
        }
        /* While the host is moving, the old interface's replies are dropped anyway. */
        if (!switching() && LP_USB_TX_RING - link.tx_len < LP_USB_TX_RESERVE) {
            break;
        }
        bool delimiter = false;
        while (n < max && link.rx_off < s->len && !delimiter) {
            uint8_t b = s->data[link.rx_off++];
            buf[n++] = b;
            delimiter = b == 0;
        }
        if (link.rx_off < s->len) {
            break; /* buf full, or the packet ended: the rest of the slot is for the next read */
        }
        bool brk = s->brk;
        link.rx_of[s->iface]--;
        link.rx_head = (uint8_t)((link.rx_head + 1u) % LP_USB_RX_SLOTS);
        link.rx_count--;
        link.rx_off = 0;
        popped = true;
        if (brk) {
            link.brk = true;
            break;
        }
        if (delimiter) {
            break;
        }
    }
    if (popped) {
        arm_outs();
    }
    return n;
}

size_t lp_usb_link_write(const uint8_t *buf, size_t len)
{
    assert(buf != NULL || len == 0);
    if (!configured() || switching()) {
        lp_usb_dev.counters.tx_dropped += len;
        return 0;
    }
    size_t room = LP_USB_TX_RING - link.tx_len;
    size_t n = len < room ? len : room;
    for (size_t k = 0; k < n; k++) {
        link.tx[(link.tx_head + link.tx_len + k) % LP_USB_TX_RING] = buf[k];
    }
    link.tx_len = (uint16_t)(link.tx_len + n);
    kick_in(link.route);
    return n;
}
