/* The link of both programs (lp_port.h): two links, USART1 (link.c) and USB (the USB core over
 * usb_otg_fs.c), carry the protocol byte stream into the one engine (the application's core, or
 * the bootloader's lp_boot; the bootloader's USB core is CDC only).
 *
 * Bytes are read from whichever link has them; replies go to the link the host last sent on, the
 * rule the USB core uses between its own interfaces (lp_usb_link.c): a host talks through one link
 * and reads only that one. So `active` is the link the last bytes came from, and it is read first.
 * These links are lp_port_link_* only while USB is in use (lp_stm32_links_update puts them in
 * link.c's lp_stm32_link_other: configured, or replies bound for USB): without a USB host the port's
 * link is USART1 alone, exactly the UART-only board's (the idle main loop reads the link at every
 * scan slot, some 100 000 times a second, so that path gets no extra work).
 *
 * A packet is not cut: while the active link is inside a packet (the last byte it gave was not the
 * 0x00 delimiter) only it is read, until LP_STM32_LINK_SWITCH_US pass with nothing from it. Then
 * that packet is given up: the other link's first bytes come after a break (lp_port_link_take_break),
 * which makes the engine drop the partial packet and count a framing error, instead of gluing the
 * two links' bytes into one corrupt packet. (A host using both links at once is not supported,
 * as with the USB core's interfaces: replies follow whichever sent last.)
 *
 * USB's own breaks (a HID report with a bad count, SPEC section 6) are passed on, so this build
 * has LP_PORT_LINK_BREAKS=1 (firmware.mk). */
#include "lp_port.h"
#include "lp_usb.h"
#include "stm32f4_port.h"

#ifndef LP_STM32_LINK_SWITCH_US
#define LP_STM32_LINK_SWITCH_US 10000u /* 10 ms: 2 KB at 2 Mbaud, 10 full-speed frames */
#endif

enum { LINK_UART = 0, LINK_USB = 1 };

static struct {
    uint8_t active;   /* the link replies go to: the one bytes last came from */
    bool inside;      /* the last byte from `active` was not a delimiter: a packet is under way */
    uint32_t last_us; /* when `active` last gave bytes */
    bool brk;         /* lp_port_link_take_break's answer */
    bool stash_full;  /* the first byte of the link switched to, held back behind the break */
    bool stash_brk;   /* and a break that came right after it */
    uint8_t stash;
} mux;

static size_t read_link(uint8_t link, uint8_t *buf, size_t max, bool *brk)
{
    *brk = false;
    if (link == LINK_UART) {
        return lp_stm32_usart_read(buf, max);
    }
    if (!lp_stm32_usb_configured) {
        return 0;
    }
    const size_t n = lp_usb_link_read(buf, max);
    *brk = lp_usb_link_take_break();
    if (n > 0u || *brk) {
        lp_stm32_usb_attention = true; /* more may wait in the USB core's slots */
    }
    return n;
}

static size_t took(const uint8_t *buf, size_t n, bool brk)
{
    mux.last_us = lp_port_micros();
    if (brk) {
        mux.inside = false; /* the engine drops the partial packet */
    } else if (n > 0u) {
        mux.inside = buf[n - 1u] != 0u;
    }
    mux.brk = brk;
    return n;
}

static size_t links_read(uint8_t *buf, size_t max)
{
    mux.brk = false;
    size_t n = 0;
    bool brk;
    if (max == 0u) {
        /* nothing */
    } else if (mux.stash_full) {
        mux.stash_full = false;
        lp_stm32_usb_attention = true; /* the rest of that link's bytes */
        buf[0] = mux.stash;
        n = took(buf, 1, mux.stash_brk);
    } else if ((n = read_link(mux.active, buf, max, &brk)) > 0u || brk) {
        n = took(buf, n, brk);
    } else if (!mux.inside) {
        const uint8_t other = (uint8_t)(mux.active ^ 1u);
        if ((n = read_link(other, buf, max, &brk)) > 0u || brk) {
            mux.active = other;
            n = took(buf, n, brk);
        }
    } else if (lp_port_micros() - mux.last_us >= LP_STM32_LINK_SWITCH_US) {
        /* The active link went silent inside a packet: if the other one has bytes, a break first
         * (the packet under way is given up), its first byte held back for the next read. */
        const uint8_t other = (uint8_t)(mux.active ^ 1u);
        const size_t got = read_link(other, &mux.stash, 1, &brk);
        if (got > 0u || brk) {
            mux.stash_full = got > 0u;
            mux.stash_brk = brk && got > 0u;
            mux.active = other;
            mux.inside = false;
            mux.last_us = lp_port_micros();
            mux.brk = true;
            lp_stm32_usb_attention = true;
        }
    }
    lp_stm32_links_update();
    return n;
}

static bool links_take_break(void) { return mux.brk; }

static size_t links_write(const uint8_t *buf, size_t len)
{
    return mux.active == LINK_USB ? lp_usb_link_write(buf, len) : lp_stm32_usart_write(buf, len);
}

/* Before a reset (lp_port_reset, through lp_stm32_link_drain): the ACK of RESET, BOOT or
 * ENTER_BOOTLOADER should reach a USB host before the device leaves the bus. The events are
 * delivered here, in the caller's context (the main loop's, the only one that calls the USB core),
 * until the host has taken every queued reply or LP_STM32_USB_DRAIN_US have passed: a host that
 * reads nothing costs that much, once. A host that misses the ACK anyway copes (SPEC section 6:
 * it opens the port again and resends). */
#ifndef LP_STM32_USB_DRAIN_US
#define LP_STM32_USB_DRAIN_US 5000u /* 5 full-speed frames: a reply of 1 KB is 17 bulk packets */
#endif

static void links_drain(void)
{
    const uint32_t t0 = lp_port_micros();
    for (uint32_t passes = 0; passes < 1000000u && !lp_usb_link_tx_done(); passes++) {
        if (lp_port_micros() - t0 >= LP_STM32_USB_DRAIN_US) {
            return;
        }
        lp_stm32_usb_poll();
    }
}

static const lp_stm32_link_ops links = {links_read, links_write, links_take_break, links_drain};

void lp_stm32_links_update(void)
{
    const bool in_use = lp_stm32_usb_configured || mux.active != LINK_UART || mux.stash_full || mux.brk;
    if (in_use && lp_stm32_link_other == NULL) {
        mux.inside = false; /* USART1 alone kept no count of packets: taken to be between two */
    }
    lp_stm32_link_other = in_use ? &links : NULL;
}
