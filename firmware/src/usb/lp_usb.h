/* The USB 2.0 full-speed device core: chapter 9 on the control pipe, one composite configuration
 * (lp_usb_config.h: CDC-ACM, vendor bulk with Microsoft OS 2.0 descriptors, HID), and the link
 * that carries the protocol byte stream over whichever of them the host uses.
 *
 * Split like TinyUSB's: this portable core reaches the hardware only through lp_usb_dcd.h, which
 * each port's device-controller driver implements (and whose events it calls). A program uses
 * the core as its link: the port's lp_port_link_read / lp_port_link_write / lp_port_link_take_break
 * call lp_usb_link_read / lp_usb_link_write / lp_usb_link_take_break.
 *
 * Not reentrant: every lp_usb_* call, the events of lp_usb_dcd.h included, comes from one
 * context (lp_usb_dcd.h says how a port with a USB interrupt does that). No allocation: one
 * static instance, every buffer bounded (LP_USB_* below). */
#ifndef LP_USB_H
#define LP_USB_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "lp_packet.h"

/* What the strings name. product: e.g. "latpanel quad1024" (the layout's name); layout_id: the
 * layout id, appended as 8 hex digits when nonzero ("latpanel quad1024 0e9ef8ac"), so that a host
 * can tell panels apart before opening one; bcd_device: bcdDevice (LP_USB_BCD_VERSION). Copied
 * at init, product up to LP_USB_PRODUCT_MAX characters (longer is cut). */
typedef struct {
    const char *product;
    uint32_t layout_id;
    uint16_t bcd_device;
} lp_usb_identity;

#define LP_USB_PRODUCT_MAX 64u

/* bcdDevice of a firmware version (major << 16) | (minor << 8) | patch: 0xMMmp, each digit of
 * major (two), minor and patch (one each) in BCD, larger values saturating at 9. A constant
 * expression, for a static lp_usb_identity. */
#define LP_USB_BCD_SAT_(x, max) ((x) > (max) ? (max) : (x))
#define LP_USB_BCD_VERSION(v)                                                                      \
    ((uint16_t)((LP_USB_BCD_SAT_(((v) >> 16) & 0xFFFFu, 99u) / 10u) << 12 |                        \
                (LP_USB_BCD_SAT_(((v) >> 16) & 0xFFFFu, 99u) % 10u) << 8 |                         \
                LP_USB_BCD_SAT_(((v) >> 8) & 0xFFu, 9u) << 4 | LP_USB_BCD_SAT_((v) & 0xFFu, 9u)))

/* The application's identity for the layout it is built for, from lp_layout.h and lp_core.h
 * (include them first): "latpanel <layout name> <layout id>". */
#define LP_USB_LAYOUT_IDENTITY {"latpanel " LP_LAYOUT_NAME, LP_LAYOUT_ID, LP_USB_BCD_VERSION(LP_FIRMWARE_VERSION)}

/* USB 2.0 9.1.1: Powered until the first bus reset (the device answers nothing), then Default,
 * Address, Configured. Suspended is not tracked (the panel draws from its own supply). */
typedef enum {
    LP_USB_POWERED = 0,
    LP_USB_DEFAULT = 1,
    LP_USB_ADDRESS = 2,
    LP_USB_CONFIGURED = 3
} lp_usb_state;

/* The interfaces that carry the stream, as the link names them. */
typedef enum {
    LP_USB_LINK_NONE = 0, /* no host bytes since the configuration */
    LP_USB_LINK_CDC = 1,
    LP_USB_LINK_VENDOR = 2,
    LP_USB_LINK_HID = 3
} lp_usb_link_iface;
#define LP_USB_LINK_IFACES 4u

/* Receive: OUT packets wait in LP_USB_RX_SLOTS slots of one packet each (an endpoint NAKs while no
 * slot is free for it: the host's flow control); transmit: a ring of LP_USB_TX_RING bytes. */
#ifndef LP_USB_RX_SLOTS
#define LP_USB_RX_SLOTS 16u
#endif
#ifndef LP_USB_TX_RING
#define LP_USB_TX_RING 2048u
#endif
/* The largest reply payload a program on the link sends: the bootloader's PONG echoes up to its
 * max_payload, 1032 (lp_boot.h); the application's replies stay within 1024 (lp_device.h). */
#ifndef LP_USB_REPLY_MAX
#define LP_USB_REPLY_MAX 1032u
#endif
/* Room the transmit ring must have before lp_usb_link_read hands out more bytes: the largest
 * reply, its flush byte, and a CREDIT the engine may send between two reads. */
#define LP_USB_TX_RESERVE (LP_WIRE_MAX(LP_USB_REPLY_MAX) + LP_WIRE_MAX(16u))

/* Starts (again) in the Powered state, every endpoint closed; reads the serial number from
 * lp_usb_port_chip_uid and builds the descriptors. */
void lp_usb_init(const lp_usb_identity *identity);

lp_usb_state lp_usb_device_state(void);
uint8_t lp_usb_device_address(void);   /* 0 until a SET_ADDRESS's status stage completed */
uint8_t lp_usb_configuration(void);    /* bConfigurationValue, 0 when not configured */
bool lp_usb_endpoint_halted(uint8_t ep_addr);

/* ---- the link (lp_port.h's link functions on a USB board) ---- */

/* Copies received stream bytes into buf: those of one interface only, and no further than the
 * first packet delimiter (0x00), so that a caller that answers each packet as it completes (the
 * protocol engine) answers one packet per call. The interface of those bytes becomes the one the
 * replies go out on. Returns 0 when nothing waits, or while the transmit ring lacks room for the
 * largest reply (LP_USB_TX_RESERVE): the host then gets NAKs on OUT instead of losing replies. */
size_t lp_usb_link_read(uint8_t *buf, size_t max);

/* True when the stream lost bytes right after what the last lp_usb_link_read returned (a HID
 * report with a count over 63, or one shorter than its count says: SPEC section 6); the caller
 * drops its partial packet and counts a framing error. Cleared by the next read. */
bool lp_usb_link_take_break(void);

/* Queues reply bytes for the interface the host last sent on; returns how many were taken (fewer
 * when the ring is full; 0 when not configured, or when the host has moved to another interface
 * and these replies would go to the one it left). */
size_t lp_usb_link_write(const uint8_t *buf, size_t len);

/* The interface replies go out on. */
lp_usb_link_iface lp_usb_link_route(void);

/* True when the host has taken every reply byte queued (the packets that carry them, and a
 * zero-length one that ends them, have completed), or when nothing can go (not configured): what
 * a port waits for, bounded, before a reset takes the device off the bus (SPEC section 6). */
bool lp_usb_link_tx_done(void);

/* CDC: the host's last SET_CONTROL_LINE_STATE DTR bit (noted, not acted on: bytes wait in the ring
 * until the host reads, whether or not a terminal raised DTR). */
bool lp_usb_cdc_dtr(void);

typedef struct {
    uint32_t bus_resets;
    uint32_t setups;         /* SETUP packets received */
    uint32_t control_stalls; /* control transfers answered with STALL */
    uint32_t rx_packets;     /* OUT packets of the stream endpoints (and HID SET_REPORTs) */
    uint32_t rx_bytes;       /* stream bytes they carried */
    uint32_t tx_bytes;       /* stream bytes the host took */
    uint32_t tx_dropped;     /* reply bytes dropped: the host had moved to another interface */
    uint32_t hid_framing;    /* HID reports with a bad count (a break each) */
    uint32_t route_changes;  /* times replies moved to another interface */
} lp_usb_counters;
const lp_usb_counters *lp_usb_get_counters(void);

#endif /* LP_USB_H */
