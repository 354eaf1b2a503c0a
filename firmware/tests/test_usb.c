/* The USB device core (firmware/src/usb) through the host port's controller model
 * (ports/host/lp_usb_host.h), as a USB host sees it: chapter 9 request by request in every device
 * state (USB 2.0 9.4, each suite names its sections), the control pipe's packets and ZLPs, halts
 * and data toggles, the class requests, and the byte stream over each interface into the real
 * protocol engine (lp_core_poll with the display double) and back. Built also with a function
 * left out (-DLP_USB_WITH_VENDOR=0: the STM32F4 OTG_FS's endpoint budget), where the suites adapt
 * to lp_usb_config.h. The descriptors' bytes are checked independently of this C by
 * tests/test_usb_descriptors.py. */
#include <stdlib.h>
#include <stdio.h>

#include "lp_boot.h"
#include "lp_core.h"
#include "lp_crc32.h"
#include "lp_decoder.h"
#include "lp_device.h"
#include "lp_display_double.h"
#include "lp_hid.h"
#include "lp_host.h"
#include "lp_layout.h"
#include "lp_messages.h"
#include "lp_packet.h"
#include "lp_test.h"
#include "lp_usb.h"
#include "lp_usb_config.h"
#include "lp_usb_host.h"
#include "lp_usb_spec.h"

#define COUNT(a) (sizeof(a) / sizeof((a)[0]))

static const lp_usb_identity ident = {"latpanel test", 0x0e9ef8acu, 0x0010u};

/* ---- control transfers ---- */

static uint8_t in_buf[4096];
static size_t in_n;

static void mk_setup(uint8_t s[8], uint8_t type, uint8_t req, uint16_t value, uint16_t index, uint16_t length)
{
    s[0] = type;
    s[1] = req;
    s[2] = (uint8_t)value;
    s[3] = (uint8_t)(value >> 8);
    s[4] = (uint8_t)index;
    s[5] = (uint8_t)(index >> 8);
    s[6] = (uint8_t)length;
    s[7] = (uint8_t)(length >> 8);
}

/* Device-to-host request: the reply in in_buf[0..in_n). */
static int ctl_in(uint8_t type, uint8_t req, uint16_t value, uint16_t index, uint16_t length)
{
    uint8_t s[8];
    mk_setup(s, type, req, value, index, length);
    return lp_usb_host_setup(s, NULL, 0, in_buf, sizeof in_buf, &in_n);
}

static int ctl_out(uint8_t type, uint8_t req, uint16_t value, uint16_t index, const uint8_t *data, uint16_t length)
{
    uint8_t s[8];
    mk_setup(s, type, req, value, index, length);
    size_t n;
    return lp_usb_host_setup(s, data, length, NULL, 0, &n);
}

static int ctl(uint8_t type, uint8_t req, uint16_t value, uint16_t index) { return ctl_out(type, req, value, index, NULL, 0); }

static int get_descriptor(uint8_t type, uint8_t index, uint16_t length)
{
    return ctl_in(0x80, LP_USB_REQ_GET_DESCRIPTOR, (uint16_t)(type << 8 | index), 0, length);
}

static uint16_t get_status(uint8_t recipient, uint16_t index, int *r)
{
    *r = ctl_in((uint8_t)(0x80u | recipient), LP_USB_REQ_GET_STATUS, 0, index, 2);
    return *r == 0 && in_n == 2 ? (uint16_t)(in_buf[0] | in_buf[1] << 8) : 0xFFFFu;
}

static void attach(const lp_usb_identity *id)
{
    lp_usb_host_init(id);
    lp_usb_host_bus_reset();
}

static void to_address(uint8_t a) { CHECK(ctl(0x00, LP_USB_REQ_SET_ADDRESS, a, 0) == 0); }

static void configure(void)
{
    attach(&ident);
    to_address(7);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    CHECK(lp_usb_device_state() == LP_USB_CONFIGURED);
}

/* The configuration descriptor's endpoint addresses, walking the descriptors by bLength. */
static size_t config_endpoints(uint8_t *eps, size_t max)
{
    CHECK(get_descriptor(LP_USB_DT_CONFIGURATION, 0, 4095) == 0);
    size_t n = 0;
    for (size_t at = 0; at + 2 <= in_n && in_buf[at] >= 2; at += in_buf[at]) {
        if (in_buf[at + 1] == LP_USB_DT_ENDPOINT && n < max) {
            eps[n++] = in_buf[at + 2];
        }
    }
    return n;
}

/* ---- the stream interfaces ---- */

typedef struct {
    lp_usb_link_iface iface;
    uint8_t out, in;
    bool hid;
    const char *name;
} stream_if;

static const stream_if streams[] = {
#if LP_USB_WITH_CDC
    {LP_USB_LINK_CDC, LP_USB_EPNUM_CDC, 0x80u | LP_USB_EPNUM_CDC, false, "cdc"},
#endif
#if LP_USB_WITH_VENDOR
    {LP_USB_LINK_VENDOR, LP_USB_EPNUM_VENDOR, 0x80u | LP_USB_EPNUM_VENDOR, false, "vendor"},
#endif
#if LP_USB_WITH_HID
    {LP_USB_LINK_HID, LP_USB_EPNUM_HID, 0x80u | LP_USB_EPNUM_HID, true, "hid"},
#endif
};

#if LP_USB_WITH_HID
static const stream_if *stream_of(lp_usb_link_iface i)
{
    for (size_t k = 0; k < COUNT(streams); k++) {
        if (streams[k].iface == i) {
            return &streams[k];
        }
    }
    return NULL;
}
#endif

/* One OUT packet of stream bytes (a HID report for HID); returns what lp_usb_host_out said. */
static int send_packet(const stream_if *s, const uint8_t *bytes, size_t n, size_t *taken)
{
    if (s->hid) {
        uint8_t report[LP_HID_REPORT_SIZE];
        *taken = lp_hid_pack(report, bytes, n);
        return lp_usb_host_out(s->out, report, sizeof report);
    }
    *taken = n < LP_USB_PACKET ? n : LP_USB_PACKET;
    return lp_usb_host_out(s->out, bytes, *taken);
}

static unsigned naks_seen;

/* Sends all bytes, polling the engine while the endpoint NAKs; false if it never took them. */
static bool send_stream(const stream_if *s, const uint8_t *bytes, size_t n, bool poll)
{
    size_t done = 0;
    for (int tries = 0; done < n && tries < 100000; tries++) {
        size_t taken;
        int r = send_packet(s, bytes + done, n - done, &taken);
        if (r == 0) {
            done += taken;
        } else {
            CHECKF(r == 1, "%s OUT answered %d", s->name, r);
            naks_seen++;
            if (!poll) {
                return false;
            }
            lp_core_poll();
        }
    }
    return done == n;
}

/* Every stream byte the interface has for the host now (until its IN endpoint NAKs). */
static size_t recv_stream(const stream_if *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    for (int k = 0; k < 10000; k++) {
        uint8_t pkt[64];
        size_t len;
        int r = lp_usb_host_in(s->in, pkt, sizeof pkt, &len);
        if (r == 1) {
            break;
        }
        CHECKF(r == 0, "%s IN answered %d", s->name, r);
        if (r != 0) {
            break;
        }
        const uint8_t *data = pkt;
        size_t count = len;
        if (s->hid) {
            CHECK(len == LP_HID_REPORT_SIZE && lp_hid_unpack(pkt, &data, &count) == LP_OK);
        }
        CHECK(n + count <= cap);
        memcpy(out + n, data, count);
        n += count;
    }
    return n;
}

/* ---- the protocol engine behind the link ---- */

static lp_decoder reply_dec;
static uint8_t reply_storage[LP_MAX_PACKET(1100)];
static uint8_t wire[LP_WIRE_MAX(1100)];
static uint16_t host_seq;

typedef struct {
    uint8_t type;
    uint16_t seq;
    uint8_t error;     /* NAK */
    uint16_t acked;    /* NAK acked_seq */
    size_t data_len;   /* PONG */
    uint32_t data_crc; /* PONG */
} reply;

static void engine_boot(void)
{
    lp_host_set_has_bootloader(-1);
    lp_host_flash_clear();
    lp_host_set_link_pipe();
    lp_host_clock_virtual(1000);
    configure(); /* lp_usb_host_init routes the host link through the USB core */
    lp_core_init();
    lp_decoder_init(&reply_dec, reply_storage, sizeof reply_storage);
    host_seq = 1;
}

static size_t encode(const lp_msg *m)
{
    size_t n = lp_msg_encode_packet(m, host_seq++, wire, sizeof wire);
    CHECK(n > 0);
    return n;
}

static size_t hello_wire(void)
{
    lp_msg m = {.type = LP_TYPE_HELLO};
    m.hello.host_version = 1;
    return encode(&m);
}

static uint8_t ping_data[1100];

static size_t ping_wire(size_t len)
{
    for (size_t i = 0; i < len; i++) {
        ping_data[i] = (uint8_t)(host_seq * 31u + i * 7u + 1u);
    }
    lp_msg m = {.type = LP_TYPE_PING};
    m.ping.data = ping_data;
    m.ping.data_len = len;
    return encode(&m);
}

/* Decodes stream bytes into replies. */
static size_t decode(const uint8_t *bytes, size_t n, reply *out, size_t max)
{
    size_t k = 0;
    for (size_t i = 0; i < n; i++) {
        lp_decode_result r = lp_decoder_push(&reply_dec, bytes[i]);
        if (r == LP_DEC_NONE) {
            continue;
        }
        CHECKF(r == LP_DEC_PACKET, "reply stream error %d", (int)r);
        if (r != LP_DEC_PACKET) {
            continue;
        }
        const lp_packet *p = lp_decoder_packet(&reply_dec);
        lp_msg m;
        CHECK(lp_msg_decode(p->type, p->payload, p->payload_len, &m) == LP_OK);
        if (k < max) {
            reply *o = &out[k];
            memset(o, 0, sizeof *o);
            o->type = p->type;
            o->seq = p->seq;
            if (m.type == LP_TYPE_NAK) {
                o->error = m.nak.error;
                o->acked = m.nak.acked_seq;
            }
            if (m.type == LP_TYPE_PONG) {
                o->data_len = m.pong.data_len;
                o->data_crc = lp_crc32_update(0, m.pong.data, m.pong.data_len);
            }
        }
        k++;
    }
    return k;
}

static uint8_t stream_buf[65536];

static void poll_engine(int times)
{
    for (int i = 0; i < times; i++) {
        lp_core_poll();
    }
}

/* ---- suites: chapter 9 ---- */

/* 9.1.1.3: nothing answers before the first reset; after it, Default at address 0, and the device
 * descriptor is readable (9.4.3), also in pieces as hosts read it first (8 or 64 bytes). */
static void powered_default(void)
{
    lp_usb_host_init(&ident);
    CHECK(lp_usb_device_state() == LP_USB_POWERED);
    CHECK(get_descriptor(LP_USB_DT_DEVICE, 0, 18) == -2);
    size_t n;
    CHECK(lp_usb_host_in(0x80, in_buf, 64, &n) == -2 && lp_usb_host_out(0x00, NULL, 0) == -2);
    lp_usb_host_bus_reset();
    CHECK(lp_usb_device_state() == LP_USB_DEFAULT && lp_usb_device_address() == 0 && lp_usb_host_address() == 0);
    CHECK(get_descriptor(LP_USB_DT_DEVICE, 0, 64) == 0 && in_n == 18);
    CHECK(in_buf[0] == 18 && in_buf[1] == LP_USB_DT_DEVICE && in_buf[7] == 64);
    CHECK((in_buf[8] | in_buf[9] << 8) == LP_USB_VID && (in_buf[10] | in_buf[11] << 8) == LP_USB_PID);
    CHECK(get_descriptor(LP_USB_DT_DEVICE, 0, 8) == 0 && in_n == 8 && in_buf[7] == 64);
    CHECK(lp_usb_get_counters()->bus_resets == 1);
}

/* 9.4.6: the address takes effect after the status stage; Default <-> Address; STALL when
 * Configured or out of range. */
static void address(void)
{
    attach(&ident);
    CHECK(ctl(0x00, LP_USB_REQ_SET_ADDRESS, 0, 0) == 0 && lp_usb_device_state() == LP_USB_DEFAULT);
    uint8_t s[8];
    mk_setup(s, 0x00, LP_USB_REQ_SET_ADDRESS, 5, 0, 0);
    CHECK(lp_usb_host_setup_packet(s) == 0);
    CHECK(lp_usb_device_address() == 0 && lp_usb_device_state() == LP_USB_DEFAULT && lp_usb_host_address() == 0);
    size_t n = 99;
    CHECK(lp_usb_host_in(0x80, in_buf, 64, &n) == 0 && n == 0); /* the status stage */
    CHECK(lp_usb_device_address() == 5 && lp_usb_device_state() == LP_USB_ADDRESS && lp_usb_host_address() == 5);
    to_address(9);
    CHECK(lp_usb_device_address() == 9 && lp_usb_device_state() == LP_USB_ADDRESS);
    /* A SET_ADDRESS whose status stage never came (a new SETUP) changes nothing. */
    mk_setup(s, 0x00, LP_USB_REQ_SET_ADDRESS, 3, 0, 0);
    CHECK(lp_usb_host_setup_packet(s) == 0);
    int r;
    CHECK(get_status(LP_USB_RECIP_DEVICE, 0, &r) == LP_USB_STATUS_SELF_POWERED && r == 0);
    CHECK(lp_usb_device_address() == 9 && lp_usb_host_address() == 9);
    CHECK(ctl(0x00, LP_USB_REQ_SET_ADDRESS, 128, 0) == -1);
    CHECK(ctl(0x00, LP_USB_REQ_SET_ADDRESS, 4, 1) == -1);   /* wIndex must be zero */
    CHECK(ctl(0x01, LP_USB_REQ_SET_ADDRESS, 4, 0) == -1);   /* to an interface */
    CHECK(ctl(0x00, LP_USB_REQ_SET_ADDRESS, 0, 0) == 0);
    CHECK(lp_usb_device_state() == LP_USB_DEFAULT && lp_usb_device_address() == 0 && lp_usb_host_address() == 0);
    to_address(7);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    CHECK(ctl(0x00, LP_USB_REQ_SET_ADDRESS, 8, 0) == -1 && lp_usb_device_address() == 7); /* Configured */
    lp_usb_host_bus_reset();
    CHECK(lp_usb_device_state() == LP_USB_DEFAULT && lp_usb_device_address() == 0 && lp_usb_host_address() == 0);
}

/* 9.4.2, 9.4.7, 9.1.1.5: GET/SET_CONFIGURATION per state, the endpoints opened and closed. */
static void configuration(void)
{
    attach(&ident);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == -1); /* Default: unspecified -> STALL */
    CHECK(ctl_in(0x80, LP_USB_REQ_GET_CONFIGURATION, 0, 0, 1) == -1);
    to_address(3);
    CHECK(ctl_in(0x80, LP_USB_REQ_GET_CONFIGURATION, 0, 0, 1) == 0 && in_n == 1 && in_buf[0] == 0);
    CHECK(ctl_in(0x80, LP_USB_REQ_GET_CONFIGURATION, 0, 0, 2) == -1); /* wLength is one */
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 2, 0) == -1 && lp_usb_device_state() == LP_USB_ADDRESS);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 0x0101, 0) == -1);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 0, 0) == 0 && lp_usb_device_state() == LP_USB_ADDRESS);
    uint8_t eps[16];
    size_t n = config_endpoints(eps, sizeof eps);
    CHECK(n == 3u * LP_USB_WITH_CDC + 2u * LP_USB_WITH_VENDOR + 2u * LP_USB_WITH_HID);
    for (size_t i = 0; i < n; i++) {
        CHECK(!lp_usb_host_ep_open(eps[i]));
    }
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0 && lp_usb_device_state() == LP_USB_CONFIGURED);
    CHECK(ctl_in(0x80, LP_USB_REQ_GET_CONFIGURATION, 0, 0, 1) == 0 && in_buf[0] == 1 && lp_usb_configuration() == 1);
    for (size_t i = 0; i < n; i++) {
        CHECKF(lp_usb_host_ep_open(eps[i]), "endpoint 0x%02x", eps[i]);
    }
    /* The stream OUT endpoints are ready to receive once configured. */
    for (size_t k = 0; k < COUNT(streams); k++) {
        CHECK(lp_usb_host_ep_receive_armed(streams[k].out));
    }
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 0, 0) == 0 && lp_usb_device_state() == LP_USB_ADDRESS);
    CHECK(lp_usb_configuration() == 0);
    for (size_t i = 0; i < n; i++) {
        CHECK(!lp_usb_host_ep_open(eps[i]));
    }
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    lp_usb_host_bus_reset();
    CHECK(lp_usb_device_state() == LP_USB_DEFAULT && lp_usb_configuration() == 0);
    for (size_t i = 0; i < n; i++) {
        CHECK(!lp_usb_host_ep_open(eps[i]));
    }
}

/* 9.4.5 GET_STATUS in each state, every recipient. */
static void status(void)
{
    attach(&ident);
    int r;
    get_status(LP_USB_RECIP_DEVICE, 0, &r);
    CHECK(r == -1); /* Default: unspecified -> STALL */
    to_address(4);
    CHECK(get_status(LP_USB_RECIP_DEVICE, 0, &r) == LP_USB_STATUS_SELF_POWERED && r == 0);
    CHECK(get_status(LP_USB_RECIP_ENDPOINT, 0x00, &r) == 0 && r == 0);
    CHECK(get_status(LP_USB_RECIP_ENDPOINT, 0x80, &r) == 0 && r == 0);
    get_status(LP_USB_RECIP_INTERFACE, 0, &r);
    CHECK(r == -1); /* Address: interfaces do not exist yet */
    get_status(LP_USB_RECIP_ENDPOINT, 0x81, &r);
    CHECK(r == -1);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    for (uint16_t i = 0; i < LP_USB_NUM_INTERFACES; i++) {
        CHECK(get_status(LP_USB_RECIP_INTERFACE, i, &r) == 0 && r == 0);
    }
    get_status(LP_USB_RECIP_INTERFACE, LP_USB_NUM_INTERFACES, &r);
    CHECK(r == -1);
    uint8_t eps[16];
    size_t n = config_endpoints(eps, sizeof eps);
    for (size_t i = 0; i < n; i++) {
        CHECK(get_status(LP_USB_RECIP_ENDPOINT, eps[i], &r) == 0 && r == 0);
        get_status(LP_USB_RECIP_ENDPOINT, (uint16_t)(0x0100u | eps[i]), &r);
        CHECK(r == -1); /* reserved bits of wIndex (9.3.4) */
    }
    get_status(LP_USB_RECIP_ENDPOINT, 0x80u | (LP_USB_MAX_EPNUM + 1u), &r);
    CHECK(r == -1);
    get_status(LP_USB_RECIP_ENDPOINT, 0x0Fu, &r);
    CHECK(r == -1);
    get_status(3, 0, &r); /* a reserved recipient */
    CHECK(r == -1);
    CHECK(ctl_in(0x80, LP_USB_REQ_GET_STATUS, 0, 0, 1) == -1); /* wLength is two */
    CHECK(ctl_in(0x80, LP_USB_REQ_GET_STATUS, 1, 0, 2) == -1); /* wValue is zero */
    uint8_t two[2] = {0, 0};
    CHECK(ctl_out(0x00, LP_USB_REQ_GET_STATUS, 0, 0, two, 2) == -1); /* host-to-device */
}

/* 9.4.1, 9.4.9, 9.4.5: ENDPOINT_HALT set and cleared on every endpoint, the data toggle reset;
 * the device features this device does not have STALL. */
static void halt(void)
{
    configure();
    uint8_t eps[16];
    size_t n = config_endpoints(eps, sizeof eps);
    int r;
    for (size_t i = 0; i < n; i++) {
        uint8_t ep = eps[i];
        CHECK(ctl(0x02, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, ep) == 0);
        CHECKF(get_status(LP_USB_RECIP_ENDPOINT, ep, &r) == LP_USB_STATUS_ENDPOINT_HALT && r == 0, "0x%02x", ep);
        CHECK(lp_usb_endpoint_halted(ep) && lp_usb_host_ep_stalled(ep));
        size_t len;
        CHECK(ep & 0x80u ? lp_usb_host_in(ep, in_buf, 64, &len) == -1 : lp_usb_host_out(ep, in_buf, 1) == -1);
        CHECK(ctl(0x02, LP_USB_REQ_CLEAR_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, ep) == 0);
        CHECK(get_status(LP_USB_RECIP_ENDPOINT, ep, &r) == 0 && r == 0);
        CHECK(!lp_usb_endpoint_halted(ep) && !lp_usb_host_ep_stalled(ep) && lp_usb_host_ep_toggle(ep) == 0);
    }
    /* The stream OUT endpoints are armed again after the clear, and CLEAR_FEATURE on an endpoint
     * that is not halted still resets its toggle (9.4.5). */
    for (size_t k = 0; k < COUNT(streams); k++) {
        const stream_if *s = &streams[k];
        CHECK(lp_usb_host_ep_receive_armed(s->out));
        uint8_t keepalive[LP_HID_REPORT_SIZE] = {0};
        CHECK(lp_usb_host_out(s->out, keepalive, s->hid ? sizeof keepalive : 0) == 0);
        CHECK(lp_usb_host_ep_toggle(s->out) == 1);
        CHECK(ctl(0x02, LP_USB_REQ_CLEAR_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, s->out) == 0);
        CHECK(lp_usb_host_ep_toggle(s->out) == 0 && lp_usb_host_ep_receive_armed(s->out));
    }
    /* EP0: clearing is a no-op, setting is refused. */
    CHECK(ctl(0x02, LP_USB_REQ_CLEAR_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, 0x00) == 0);
    CHECK(ctl(0x02, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, 0x80) == -1);
    CHECK(ctl(0x02, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, 0x8F) == -1); /* no such endpoint */
    CHECK(ctl(0x02, LP_USB_REQ_SET_FEATURE, 5, eps[0]) == -1);                         /* no such feature */
    CHECK(ctl(0x00, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_DEVICE_REMOTE_WAKEUP, 0) == -1);
    CHECK(ctl(0x00, LP_USB_REQ_CLEAR_FEATURE, LP_USB_FEATURE_DEVICE_REMOTE_WAKEUP, 0) == -1);
    CHECK(ctl(0x00, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_TEST_MODE, 0x0100) == -1);
    CHECK(ctl(0x01, LP_USB_REQ_SET_FEATURE, 0, 0) == -1); /* interfaces have no features */
    CHECK(ctl_out(0x02, LP_USB_REQ_SET_FEATURE, 0, eps[0], (const uint8_t[]){0}, 1) == -1);
    /* SET_INTERFACE (9.4.10) and SET_CONFIGURATION (9.1.1.5) clear halts too. */
    const stream_if *s = &streams[0];
    CHECK(ctl(0x02, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, s->out) == 0);
    uint16_t itf = (uint16_t)(s->iface == LP_USB_LINK_CDC ? LP_USB_ITF_CDC_DATA
                                                          : s->iface == LP_USB_LINK_VENDOR ? LP_USB_ITF_VENDOR : LP_USB_ITF_HID);
    CHECK(ctl(0x01, LP_USB_REQ_SET_INTERFACE, 0, itf) == 0 && !lp_usb_endpoint_halted(s->out));
    CHECK(ctl(0x02, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, s->in) == 0);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0 && !lp_usb_endpoint_halted(s->in));
    CHECK(!lp_usb_host_ep_stalled(s->in));
    /* Address state: only EP0 may be named. */
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 0, 0) == 0);
    CHECK(ctl(0x02, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, s->in) == -1);
    CHECK(ctl(0x02, LP_USB_REQ_CLEAR_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, 0x00) == 0);
}

/* A halted IN endpoint keeps the stream bytes of the packet the halt dropped: they go out after
 * the clear, in order. */
static void halt_keeps_data(void)
{
    configure();
    for (size_t k = 0; k < COUNT(streams); k++) {
        const stream_if *s = &streams[k];
        size_t taken;
        CHECK(send_packet(s, (const uint8_t[]){0x55}, 1, &taken) == 0 && taken == 1);
        uint8_t got[8];
        CHECK(lp_usb_link_read(got, sizeof got) == 1 && got[0] == 0x55 && lp_usb_link_route() == s->iface);
        uint8_t msg[100];
        for (size_t i = 0; i < sizeof msg; i++) {
            msg[i] = (uint8_t)(i + 1);
        }
        CHECK(lp_usb_link_write(msg, sizeof msg) == sizeof msg);
        CHECK(lp_usb_host_ep_in_armed(s->in));
        CHECK(ctl(0x02, LP_USB_REQ_SET_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, s->in) == 0);
        size_t len;
        CHECK(lp_usb_host_in(s->in, stream_buf, 64, &len) == -1);
        CHECK(ctl(0x02, LP_USB_REQ_CLEAR_FEATURE, LP_USB_FEATURE_ENDPOINT_HALT, s->in) == 0);
        CHECK(recv_stream(s, stream_buf, sizeof stream_buf) == sizeof msg && memcmp(stream_buf, msg, sizeof msg) == 0);
    }
}

/* 9.4.4, 9.4.10: one setting, 0, per interface; Configured only. */
static void interfaces(void)
{
    attach(&ident);
    to_address(2);
    CHECK(ctl_in(0x81, LP_USB_REQ_GET_INTERFACE, 0, 0, 1) == -1);
    CHECK(ctl(0x01, LP_USB_REQ_SET_INTERFACE, 0, 0) == -1);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    for (uint16_t i = 0; i < LP_USB_NUM_INTERFACES; i++) {
        CHECK(ctl_in(0x81, LP_USB_REQ_GET_INTERFACE, 0, i, 1) == 0 && in_n == 1 && in_buf[0] == 0);
        CHECK(ctl(0x01, LP_USB_REQ_SET_INTERFACE, 0, i) == 0);
        CHECK(ctl(0x01, LP_USB_REQ_SET_INTERFACE, 1, i) == -1);
    }
    CHECK(ctl_in(0x81, LP_USB_REQ_GET_INTERFACE, 0, LP_USB_NUM_INTERFACES, 1) == -1);
    CHECK(ctl(0x01, LP_USB_REQ_SET_INTERFACE, 0, LP_USB_NUM_INTERFACES) == -1);
    CHECK(ctl_in(0x81, LP_USB_REQ_GET_INTERFACE, 0, 0, 2) == -1);
    CHECK(ctl_in(0x80, LP_USB_REQ_GET_INTERFACE, 0, 0, 1) == -1); /* to the device */
}

static void check_string(uint8_t index, const char *text)
{
    CHECKF(get_descriptor(LP_USB_DT_STRING, index, 255) == 0, "string %u", index);
    size_t n = strlen(text);
    CHECKF(in_n == 2 + 2 * n && in_buf[0] == in_n && in_buf[1] == LP_USB_DT_STRING, "string %u: %zu bytes", index, in_n);
    for (size_t i = 0; i < n && 2 + 2 * i + 1 < in_n; i++) {
        CHECKF(in_buf[2 + 2 * i] == (uint8_t)text[i] && in_buf[3 + 2 * i] == 0, "string %u char %zu", index, i);
    }
}

/* 9.4.3, 9.6: every descriptor readable in every state, and a shorter wLength gets the same
 * bytes cut (9.3.5); the ones a full-speed-only device has not are a request error. */
static void descriptors(void)
{
    attach(&ident);
    static uint8_t full[512];
    for (int state = 0; state < 3; state++) {
        if (state == 1) {
            to_address(6);
        } else if (state == 2) {
            CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
        }
        CHECK(get_descriptor(LP_USB_DT_CONFIGURATION, 0, 9) == 0 && in_n == 9);
        uint16_t total = (uint16_t)(in_buf[2] | in_buf[3] << 8);
        CHECK(total > 9 && total < sizeof full);
        CHECK(get_descriptor(LP_USB_DT_CONFIGURATION, 0, 4095) == 0 && in_n == total);
        memcpy(full, in_buf, total);
        for (uint16_t len = 1; len <= total + 70u; len++) {
            CHECK(get_descriptor(LP_USB_DT_CONFIGURATION, 0, len) == 0);
            CHECKF(in_n == (len < total ? len : total) && memcmp(in_buf, full, in_n) == 0, "wLength %u", len);
        }
        CHECK(get_descriptor(LP_USB_DT_CONFIGURATION, 0, 0) == 0 && in_n == 0); /* no data stage */
        CHECK(get_descriptor(LP_USB_DT_CONFIGURATION, 1, 9) == -1);           /* one configuration */
        CHECK(get_descriptor(LP_USB_DT_DEVICE, 1, 18) == -1);
        CHECK(get_descriptor(LP_USB_DT_DEVICE_QUALIFIER, 0, 10) == -1); /* full-speed only, 9.6.2 */
        CHECK(get_descriptor(LP_USB_DT_OTHER_SPEED_CONFIGURATION, 0, 9) == -1);
        CHECK(get_descriptor(LP_USB_DT_INTERFACE, 0, 9) == -1);
        CHECK(get_descriptor(LP_USB_DT_ENDPOINT, 0, 7) == -1);
        CHECK(get_descriptor(0, 0, 7) == -1);
        CHECK(get_descriptor(LP_USB_DT_BOS, 0, 5) == (LP_USB_WITH_VENDOR ? 0 : -1));
        CHECK(get_descriptor(LP_USB_DT_STRING, 0, 255) == 0 && in_n == 4 && in_buf[0] == 4 && in_buf[2] == 0x09 &&
              in_buf[3] == 0x04);
        check_string(LP_USB_STR_MANUFACTURER, "latpanel");
        check_string(LP_USB_STR_PRODUCT, "latpanel test 0e9ef8ac");
        check_string(LP_USB_STR_SERIAL, "4C5000010203040506070809");
        CHECK(get_descriptor(LP_USB_DT_STRING, LP_USB_STR_COUNT, 255) == -1);
        CHECK(get_descriptor(LP_USB_DT_STRING, 0xEE, 255) == -1); /* no Microsoft OS 1.0 string */
        CHECK(ctl_in(0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_STRING << 8 | LP_USB_STR_PRODUCT, 0, 255) == 0);
        CHECK(ctl_in(0x82, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_DEVICE << 8, 0, 18) == -1); /* to an endpoint */
    }
    /* The serial number is the port's UID; the layout id is left out when 0. */
    static const uint8_t uid[12] = {0xDE, 0xAD, 0xBE, 0xEF, 0x00, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77};
    lp_usb_host_set_uid(uid);
    const lp_usb_identity boot = {"latpanel bootloader", 0, 0x0100};
    attach(&boot);
    check_string(LP_USB_STR_SERIAL, "DEADBEEF0011223344556677");
    check_string(LP_USB_STR_PRODUCT, "latpanel bootloader");
    CHECK(get_descriptor(LP_USB_DT_DEVICE, 0, 18) == 0 && in_buf[12] == 0x00 && in_buf[13] == 0x01);
    static const uint8_t default_uid[12] = {0x4C, 0x50, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9};
    lp_usb_host_set_uid(default_uid);
    CHECK(LP_USB_BCD_VERSION(0x000100u) == 0x0010u && LP_USB_BCD_VERSION(0x0C0203u) == 0x1223u &&
          LP_USB_BCD_VERSION(0x7FFFFFu) == 0x9999u);
    /* What an application built for a layout calls itself. */
    static const lp_usb_identity app = LP_USB_LAYOUT_IDENTITY;
    attach(&app);
    char product[80];
    snprintf(product, sizeof product, "latpanel %s %08x", LP_LAYOUT_NAME, (unsigned)LP_LAYOUT_ID);
    check_string(LP_USB_STR_PRODUCT, product);
    CHECK(get_descriptor(LP_USB_DT_DEVICE, 0, 18) == 0 && (in_buf[12] | in_buf[13] << 8) == LP_USB_BCD_VERSION(LP_FIRMWARE_VERSION));
}

/* The data stage's packets for a reply of reply_len bytes asked with wLength length, read one IN
 * transaction at a time; compared with 8.5.3.2's rule: full packets, then a short one, or a
 * zero-length one when the data is a multiple of 64 shorter than wLength. */
static void check_packets(uint8_t type, uint8_t req, uint16_t value, uint16_t index, uint16_t length,
                          size_t reply_len)
{
    uint8_t s[8];
    mk_setup(s, type, req, value, index, length);
    CHECK(lp_usb_host_setup_packet(s) == 0);
    size_t expect_total = reply_len < length ? reply_len : length, got = 0;
    for (int k = 0;; k++) {
        size_t n;
        int r = lp_usb_host_in(0x80, in_buf, 64, &n);
        CHECKF(r == 0, "packet %d answered %d", k, r);
        if (r != 0) {
            return;
        }
        size_t want = expect_total - got < 64 ? expect_total - got : 64;
        CHECKF(n == want, "wLength %u packet %d: %zu bytes, wanted %zu", length, k, n, want);
        got += n;
        if (n < 64 || got == length) {
            break;
        }
    }
    CHECK(got == expect_total);
    size_t n;
    CHECK(lp_usb_host_in(0x80, in_buf, 64, &n) == 1); /* nothing more: NAK until the status */
    CHECK(lp_usb_host_out(0x00, NULL, 0) == 0);
}

static void zlp(void)
{
    /* A product string of 31 characters is a 64-byte descriptor, 63 characters 128 bytes. */
    const lp_usb_identity i64 = {"latpanel-0123456789-0123456789-", 0, 0};
    attach(&i64);
    for (uint16_t len = 1; len <= 300; len++) {
        check_packets(0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_STRING << 8 | LP_USB_STR_PRODUCT, 0, len, 64);
    }
    const lp_usb_identity i128 = {"latpanel-0123456789-0123456789-0123456789-0123456789-0123456789", 0, 0};
    attach(&i128);
    check_packets(0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_STRING << 8 | LP_USB_STR_PRODUCT, 0, 255, 128);
    check_packets(0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_STRING << 8 | LP_USB_STR_PRODUCT, 0, 128, 128);
    check_packets(0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_STRING << 8 | LP_USB_STR_PRODUCT, 0, 127, 128);
    /* Every length of the configuration descriptor. */
    attach(&ident);
    CHECK(get_descriptor(LP_USB_DT_CONFIGURATION, 0, 9) == 0);
    uint16_t total = (uint16_t)(in_buf[2] | in_buf[3] << 8);
    for (uint16_t len = 1; len <= 400; len++) {
        check_packets(0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_CONFIGURATION << 8, 0, len, total);
    }
#if LP_USB_WITH_HID
    /* The HID input report over the control pipe: exactly one packet. */
    to_address(1);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    check_packets(0xA1, LP_HID_REQ_GET_REPORT, LP_HID_REPORT_INPUT << 8, LP_USB_ITF_HID, 64, 64);
    check_packets(0xA1, LP_HID_REQ_GET_REPORT, LP_HID_REPORT_INPUT << 8, LP_USB_ITF_HID, 65, 64);
    check_packets(0xA1, LP_HID_REQ_GET_REPORT, LP_HID_REPORT_INPUT << 8, LP_USB_ITF_HID, 1000, 64);
#endif
}

/* 8.5.3: the host may end a data stage early with its status; a SETUP ends any transfer; a STALL
 * lasts until the next SETUP; data beyond wLength, or in the status stage, is a protocol error. */
static void control_protocol(void)
{
    configure();
    uint8_t s[8];
    size_t n;
    mk_setup(s, 0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_CONFIGURATION << 8, 0, 255);
    CHECK(lp_usb_host_setup_packet(s) == 0);
    CHECK(lp_usb_host_in(0x80, in_buf, 64, &n) == 0 && n == 64);
    CHECK(lp_usb_host_out(0x00, NULL, 0) == 0); /* early status */
    int r;
    CHECK(get_status(LP_USB_RECIP_DEVICE, 0, &r) == LP_USB_STATUS_SELF_POWERED && r == 0);
    /* A SETUP in the middle of a data stage. */
    CHECK(lp_usb_host_setup_packet(s) == 0);
    CHECK(lp_usb_host_in(0x80, in_buf, 64, &n) == 0 && n == 64);
    CHECK(get_descriptor(LP_USB_DT_DEVICE, 0, 18) == 0 && in_n == 18 && in_buf[1] == LP_USB_DT_DEVICE);
    /* The STALL holds both directions until the next SETUP. */
    mk_setup(s, 0x80, LP_USB_REQ_SYNCH_FRAME, 0, 0, 2);
    CHECK(lp_usb_host_setup_packet(s) == 0);
    CHECK(lp_usb_host_in(0x80, in_buf, 64, &n) == -1 && lp_usb_host_out(0x00, NULL, 0) == -1);
    CHECK(lp_usb_host_ep_stalled(0x00) && lp_usb_host_ep_stalled(0x80));
    CHECK(get_status(LP_USB_RECIP_DEVICE, 0, &r) == LP_USB_STATUS_SELF_POWERED && r == 0);
    CHECK(!lp_usb_host_ep_stalled(0x00));
    /* Status OUT carrying data. */
    mk_setup(s, 0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_DEVICE << 8, 0, 18);
    CHECK(lp_usb_host_setup_packet(s) == 0);
    CHECK(lp_usb_host_in(0x80, in_buf, 64, &n) == 0 && n == 18);
    CHECK(lp_usb_host_out(0x00, in_buf, 1) == 0 && lp_usb_host_ep_stalled(0x80));
#if LP_USB_WITH_CDC
    /* More OUT data than wLength announced. */
    mk_setup(s, 0x21, LP_CDC_REQ_SET_LINE_CODING, 0, LP_USB_ITF_CDC_COMM, 7);
    CHECK(lp_usb_host_setup_packet(s) == 0);
    uint8_t eight[8] = {1, 2, 3, 4, 5, 6, 7, 8};
    CHECK(lp_usb_host_out(0x00, eight, 8) == 0 && lp_usb_host_ep_stalled(0x00));
    /* A data stage in two packets with an IN token between them: NAK (nothing to send). */
#endif
    uint32_t stalls = lp_usb_get_counters()->control_stalls;
    CHECK(get_descriptor(LP_USB_DT_DEVICE_QUALIFIER, 0, 10) == -1);
    CHECK(lp_usb_get_counters()->control_stalls == stalls + 1);
    /* The host port refuses transactions that cannot be (nothing reaches the device). */
    mk_setup(s, 0x80, LP_USB_REQ_GET_DESCRIPTOR, LP_USB_DT_DEVICE << 8, 0, 18);
    CHECK(lp_usb_host_setup(s, NULL, 0, in_buf, 17, &n) == -2);
    mk_setup(s, 0x00, LP_USB_REQ_SET_ADDRESS, 1, 0, 0);
    CHECK(lp_usb_host_setup(s, in_buf, 1, NULL, 0, &n) == -2);
    CHECK(lp_usb_host_out(0x00, in_buf, 65) == -2 && lp_usb_host_out(0x80, in_buf, 1) == -2);
    CHECK(lp_usb_host_in(0x00, in_buf, 64, &n) == -2 && lp_usb_host_in(0x8F, in_buf, 64, &n) == -2);
    CHECK(lp_usb_host_out(0x0F, in_buf, 1) == -2 && lp_usb_host_out(0x12, in_buf, 1) == -2);
    CHECK(lp_usb_host_out(streams[0].out, in_buf, 65) == -2);
    CHECK(lp_usb_device_address() == 7);
}

/* Table 9-4 and the class tables: every request code this device does not serve, of every type
 * and recipient, in every state, is a STALL (and changes nothing). */
static bool served(uint8_t type, uint8_t req)
{
    switch (type & LP_USB_TYPE_MASK) {
    case LP_USB_TYPE_STANDARD: return req <= LP_USB_REQ_SYNCH_FRAME && req != 2 && req != 4;
    case LP_USB_TYPE_CLASS:
        return (type & LP_USB_RECIP_MASK) == LP_USB_RECIP_INTERFACE &&
               ((req >= LP_CDC_REQ_SET_LINE_CODING && req <= LP_CDC_REQ_SET_CONTROL_LINE_STATE) ||
                (req >= LP_HID_REQ_GET_REPORT && req <= LP_HID_REQ_GET_PROTOCOL) ||
                (req >= LP_HID_REQ_SET_REPORT && req <= LP_HID_REQ_SET_PROTOCOL));
    case LP_USB_TYPE_VENDOR: return req == LP_USB_MS_VENDOR_CODE;
    default: return false;
    }
}

static void unsupported_stall(void)
{
    attach(&ident);
    for (int state = 0; state < 3; state++) {
        if (state == 1) {
            to_address(5);
        } else if (state == 2) {
            CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
        }
        lp_usb_state before = lp_usb_device_state();
        for (unsigned t = 0; t < 256; t++) {
            if ((t & LP_USB_RECIP_MASK) > 3) {
                continue;
            }
            for (unsigned req = 0; req < 256; req++) {
                if (served((uint8_t)t, (uint8_t)req)) {
                    continue;
                }
                for (uint16_t index = 0; index < 4; index++) {
                    int r = t & LP_USB_DIR_IN ? ctl_in((uint8_t)t, (uint8_t)req, 0, index, 8)
                                              : ctl((uint8_t)t, (uint8_t)req, 0, index);
                    CHECKF(r == -1, "type 0x%02x request %u index %u in state %d: %d", t, req, index, state, r);
                }
            }
        }
        CHECK(lp_usb_device_state() == before);
    }
    /* Served codes with wrong fields: a few per request. */
    CHECK(ctl_in(0xC0, LP_USB_MS_VENDOR_CODE, 0, 8, 255) == -1); /* MS OS 2.0 alternate enumeration */
    CHECK(ctl_in(0xC0, LP_USB_MS_VENDOR_CODE, 1, LP_MSOS20_DESCRIPTOR_INDEX, 255) == -1);
    CHECK(ctl_in(0xC1, LP_USB_MS_VENDOR_CODE, 0, LP_MSOS20_DESCRIPTOR_INDEX, 255) == -1);
    CHECK(ctl(0x40, LP_USB_MS_VENDOR_CODE, 0, LP_MSOS20_DESCRIPTOR_INDEX) == (LP_USB_WITH_VENDOR ? 0 : -1));
    CHECK(ctl_in(0xA1, LP_CDC_REQ_GET_LINE_CODING, 0, LP_USB_NUM_INTERFACES, 7) == -1);
    CHECK(ctl_in(0xA1, LP_CDC_REQ_GET_LINE_CODING, 0, 0x0100, 7) == -1);
    CHECK(ctl_in(0xA2, LP_CDC_REQ_GET_LINE_CODING, 0, 0, 7) == -1);
}

#if LP_USB_WITH_CDC
/* PSTN 6.3: line coding and control lines, to the communication interface of a configured
 * device; the others STALL. */
static void cdc_requests(void)
{
    attach(&ident);
    to_address(3);
    CHECK(ctl_in(0xA1, LP_CDC_REQ_GET_LINE_CODING, 0, LP_USB_ITF_CDC_COMM, 7) == -1); /* not configured */
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    CHECK(ctl_in(0xA1, LP_CDC_REQ_GET_LINE_CODING, 0, LP_USB_ITF_CDC_COMM, 7) == 0 && in_n == 7);
    CHECK(in_buf[6] == 8 && in_buf[4] == 0 && in_buf[5] == 0); /* 8N1 */
    static const uint8_t coding[7] = {0x00, 0xC2, 0x01, 0x00, 2, 1, 7}; /* 115200, 2 stop bits, odd, 7 bits */
    CHECK(ctl_out(0x21, LP_CDC_REQ_SET_LINE_CODING, 0, LP_USB_ITF_CDC_COMM, coding, 7) == 0);
    CHECK(ctl_in(0xA1, LP_CDC_REQ_GET_LINE_CODING, 0, LP_USB_ITF_CDC_COMM, 7) == 0 && memcmp(in_buf, coding, 7) == 0);
    CHECK(ctl_in(0xA1, LP_CDC_REQ_GET_LINE_CODING, 0, LP_USB_ITF_CDC_COMM, 3) == 0 && in_n == 3);
    CHECK(ctl_out(0x21, LP_CDC_REQ_SET_LINE_CODING, 0, LP_USB_ITF_CDC_COMM, coding, 6) == -1);
    CHECK(ctl_out(0x21, LP_CDC_REQ_SET_LINE_CODING, 0, LP_USB_ITF_CDC_DATA, coding, 7) == -1);
    CHECK(!lp_usb_cdc_dtr());
    CHECK(ctl(0x21, LP_CDC_REQ_SET_CONTROL_LINE_STATE, 0x0003, LP_USB_ITF_CDC_COMM) == 0 && lp_usb_cdc_dtr());
    CHECK(ctl(0x21, LP_CDC_REQ_SET_CONTROL_LINE_STATE, 0x0002, LP_USB_ITF_CDC_COMM) == 0 && !lp_usb_cdc_dtr());
    CHECK(ctl(0x21, LP_CDC_REQ_SET_CONTROL_LINE_STATE, 0x0004, LP_USB_ITF_CDC_COMM) == -1);
    CHECK(ctl(0x21, 0x23, 0xFFFF, LP_USB_ITF_CDC_COMM) == -1); /* SEND_BREAK */
    CHECK(ctl_out(0x21, 0x00, 0, LP_USB_ITF_CDC_COMM, coding, 7) == -1); /* SEND_ENCAPSULATED_COMMAND */
    /* A bus reset forgets the line state. */
    lp_usb_host_bus_reset();
    CHECK(!lp_usb_cdc_dtr());
}
#endif

#if LP_USB_WITH_HID
/* HID 7.1, 7.2: the class descriptors, idle rate, reports over the control pipe; no boot
 * protocol. */
static void hid_requests(void)
{
    configure();
    CHECK(get_descriptor(LP_USB_DT_CONFIGURATION, 0, 4095) == 0);
    size_t total = in_n, hid_at = 0;
    static uint8_t config[512];
    memcpy(config, in_buf, total);
    for (size_t at = 0; at + 2 <= total; at += config[at]) {
        if (config[at + 1] == LP_HID_DT_HID) {
            hid_at = at;
        }
    }
    CHECK(hid_at != 0);
    CHECK(ctl_in(0x81, LP_USB_REQ_GET_DESCRIPTOR, LP_HID_DT_HID << 8, LP_USB_ITF_HID, 255) == 0);
    CHECK(in_n == 9 && memcmp(in_buf, config + hid_at, 9) == 0);
    uint16_t report_len = (uint16_t)(config[hid_at + 7] | config[hid_at + 8] << 8);
    CHECK(ctl_in(0x81, LP_USB_REQ_GET_DESCRIPTOR, LP_HID_DT_REPORT << 8, LP_USB_ITF_HID, 255) == 0);
    CHECK(in_n == report_len && in_buf[0] == LP_HID_USAGE_PAGE_2 && in_buf[1] == 0x00 && in_buf[2] == 0xFF);
    CHECK(ctl_in(0x81, LP_USB_REQ_GET_DESCRIPTOR, LP_HID_DT_REPORT << 8, 0, 255) == (LP_USB_ITF_HID == 0 ? 0 : -1));
    CHECK(ctl_in(0x81, LP_USB_REQ_GET_DESCRIPTOR, LP_HID_DT_REPORT << 8 | 1, LP_USB_ITF_HID, 255) == -1);
    CHECK(ctl_in(0x81, LP_USB_REQ_GET_DESCRIPTOR, 0x23 << 8, LP_USB_ITF_HID, 255) == -1); /* physical */
    CHECK(ctl(0x21, LP_HID_REQ_SET_IDLE, 0x0400, LP_USB_ITF_HID) == 0);
    CHECK(ctl_in(0xA1, LP_HID_REQ_GET_IDLE, 0, LP_USB_ITF_HID, 1) == 0 && in_n == 1 && in_buf[0] == 4);
    CHECK(ctl(0x21, LP_HID_REQ_SET_IDLE, 0x0001, LP_USB_ITF_HID) == -1); /* report ids are not used */
    CHECK(ctl_in(0xA1, LP_HID_REQ_GET_REPORT, LP_HID_REPORT_INPUT << 8, LP_USB_ITF_HID, 64) == 0 && in_n == 64);
    CHECK(in_buf[0] == 0); /* a keep-alive */
    CHECK(ctl_in(0xA1, LP_HID_REQ_GET_REPORT, LP_HID_REPORT_OUTPUT << 8, LP_USB_ITF_HID, 64) == -1);
    CHECK(ctl_in(0xA1, LP_HID_REQ_GET_REPORT, 3 << 8, LP_USB_ITF_HID, 64) == -1); /* feature */
    CHECK(ctl_in(0xA1, LP_HID_REQ_GET_REPORT, LP_HID_REPORT_INPUT << 8 | 1, LP_USB_ITF_HID, 64) == -1);
    CHECK(ctl_in(0xA1, LP_HID_REQ_GET_PROTOCOL, 0, LP_USB_ITF_HID, 1) == -1);
    CHECK(ctl(0x21, LP_HID_REQ_SET_PROTOCOL, 0, LP_USB_ITF_HID) == -1);
    /* SET_REPORT(output): stream bytes, like an interrupt OUT report. */
    uint8_t report[64];
    static const uint8_t bytes[5] = {0x11, 0x22, 0x33, 0x00, 0x44};
    lp_hid_pack(report, bytes, sizeof bytes);
    CHECK(ctl_out(0x21, LP_HID_REQ_SET_REPORT, LP_HID_REPORT_OUTPUT << 8, LP_USB_ITF_HID, report, 64) == 0);
    uint8_t got[16];
    CHECK(lp_usb_link_read(got, sizeof got) == 4 && memcmp(got, bytes, 4) == 0); /* up to the delimiter */
    CHECK(lp_usb_link_route() == LP_USB_LINK_HID);
    CHECK(lp_usb_link_read(got, sizeof got) == 1 && got[0] == 0x44);
    CHECK(ctl_out(0x21, LP_HID_REQ_SET_REPORT, LP_HID_REPORT_INPUT << 8, LP_USB_ITF_HID, report, 64) == -1);
    uint8_t big[65] = {0};
    CHECK(ctl_out(0x21, LP_HID_REQ_SET_REPORT, LP_HID_REPORT_OUTPUT << 8, LP_USB_ITF_HID, big, 65) == -1);
    /* SET_REPORT while every slot is taken: refused. */
    unsigned accepted = 0;
    for (int k = 0; k < 100; k++) {
        accepted += ctl_out(0x21, LP_HID_REQ_SET_REPORT, LP_HID_REPORT_OUTPUT << 8, LP_USB_ITF_HID, report, 64) == 0;
    }
    CHECK(accepted > 0 && accepted < 100);
}
#endif

#if LP_USB_WITH_VENDOR
/* MSOS20 table 8: the set through the vendor request named in the BOS, from the Address state. */
static void msos20(void)
{
    attach(&ident);
    CHECK(ctl_in(0xC0, LP_USB_MS_VENDOR_CODE, 0, LP_MSOS20_DESCRIPTOR_INDEX, 255) == -1); /* Default */
    to_address(9);
    CHECK(get_descriptor(LP_USB_DT_BOS, 0, 255) == 0 && in_n == 33);
    uint16_t set_len = (uint16_t)(in_buf[5 + 24] | in_buf[5 + 25] << 8);
    uint8_t code = in_buf[5 + 26];
    CHECK(code == LP_USB_MS_VENDOR_CODE);
    CHECK(ctl_in(0xC0, code, 0, LP_MSOS20_DESCRIPTOR_INDEX, 1024) == 0 && in_n == set_len);
    CHECK((in_buf[8] | in_buf[9] << 8) == set_len);
    CHECK(ctl_in(0xC0, code, 0, LP_MSOS20_DESCRIPTOR_INDEX, 10) == 0 && in_n == 10);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    CHECK(ctl_in(0xC0, code, 0, LP_MSOS20_DESCRIPTOR_INDEX, 1024) == 0 && in_n == set_len);
    check_packets(0xC0, code, 0, LP_MSOS20_DESCRIPTOR_INDEX, 1024, set_len);
}
#endif

/* ---- suites: the stream ---- */

/* Each interface carries the stream into the engine (lp_device_rx through lp_core_poll), and the
 * replies come back on the interface the bytes came from, nowhere else. */
static void stream_each_interface(void)
{
    for (size_t k = 0; k < COUNT(streams); k++) {
        const stream_if *s = &streams[k];
        engine_boot();
        size_t n = hello_wire();
        CHECK(send_stream(s, wire, n, true));
        poll_engine(4);
        CHECK(lp_usb_link_route() == s->iface);
        for (size_t j = 0; j < COUNT(streams); j++) {
            if (j != k) {
                size_t len;
                CHECKF(lp_usb_host_in(streams[j].in, in_buf, 64, &len) == 1, "%s answered on %s", s->name,
                       streams[j].name);
            }
        }
        reply r[8];
        size_t got = recv_stream(s, stream_buf, sizeof stream_buf);
        CHECKF(decode(stream_buf, got, r, COUNT(r)) == 1 && r[0].type == LP_TYPE_INFO, "%s: no INFO", s->name);
        /* A PING whose PONG spans many packets. */
        n = ping_wire(900);
        uint32_t crc = lp_crc32_update(0, ping_data, 900);
        CHECK(send_stream(s, wire, n, true));
        poll_engine(4);
        got = recv_stream(s, stream_buf, sizeof stream_buf);
        CHECKF(decode(stream_buf, got, r, COUNT(r)) == 1 && r[0].type == LP_TYPE_PONG && r[0].data_len == 900 &&
                   r[0].data_crc == crc,
               "%s: PONG", s->name);
        CHECK(lp_device_counters()->tx_short_writes == 0);
    }
}

/* The host moves to another interface: what was queued for the old one is dropped, the new one
 * gets its replies, nothing deadlocks. */
static void stream_switch(void)
{
    if (COUNT(streams) < 2) {
        return;
    }
    const stream_if *a = &streams[0], *b = &streams[COUNT(streams) - 1];
    engine_boot();
    size_t n = hello_wire();
    CHECK(send_stream(a, wire, n, true));
    poll_engine(4); /* INFO queued on a, not read */
    CHECK(lp_usb_link_route() == a->iface);
    n = hello_wire();
    CHECK(send_stream(b, wire, n, true));
    poll_engine(4);
    CHECK(lp_usb_link_route() == b->iface && lp_usb_get_counters()->route_changes == 1);
    CHECK(lp_usb_get_counters()->tx_dropped > 0);
    reply r[8];
    size_t got = recv_stream(b, stream_buf, sizeof stream_buf);
    CHECK(decode(stream_buf, got, r, COUNT(r)) == 1 && r[0].type == LP_TYPE_INFO && r[0].seq == 1);
    /* a: at most the packet that was armed before the switch, then nothing. */
    size_t stale = recv_stream(a, stream_buf, sizeof stream_buf);
    CHECK(stale <= LP_HID_MAX_DATA + 1u);
    /* The old interface's host starts again: the route moves back. */
    lp_decoder_reset(&reply_dec);
    n = hello_wire();
    static const uint8_t flush = 0;
    CHECK(send_stream(a, &flush, 1, true) && send_stream(a, wire, n, true));
    poll_engine(4);
    got = recv_stream(a, stream_buf, sizeof stream_buf);
    CHECK(decode(stream_buf, got, r, COUNT(r)) == 1 && r[0].type == LP_TYPE_INFO);
    CHECK(lp_usb_link_route() == a->iface);
}

/* Flow control on receive: while the engine does not read, the OUT endpoint NAKs once the slots
 * are taken (keeping one for each other interface), and every byte arrives once it reads again:
 * each PING answered, in order. */
static void stream_out_nak(void)
{
    for (size_t k = 0; k < COUNT(streams); k++) {
        const stream_if *s = &streams[k];
        engine_boot();
        size_t n = hello_wire();
        CHECK(send_stream(s, wire, n, true));
        poll_engine(2);
        recv_stream(s, stream_buf, sizeof stream_buf);
        lp_decoder_reset(&reply_dec);
        /* 60 PINGs of 40 bytes back to back. */
        static uint8_t pings[60 * 64];
        size_t len = 0;
        uint32_t crcs[60];
        for (int i = 0; i < 60; i++) {
            size_t w = ping_wire(40);
            crcs[i] = lp_crc32_update(0, ping_data, 40);
            memcpy(pings + len, wire, w);
            len += w;
        }
        /* Without polling: the endpoint takes packets until its slots are gone. */
        size_t done = 0;
        unsigned accepted = 0;
        for (;;) {
            size_t taken;
            int r = send_packet(s, pings + done, len - done, &taken);
            if (r != 0) {
                CHECK(r == 1);
                break;
            }
            done += taken;
            accepted++;
        }
        CHECKF(accepted == LP_USB_RX_SLOTS - (COUNT(streams) - 1u), "%s took %u packets", s->name, accepted);
        size_t got = 0;
        naks_seen = 0;
        while (done < len) {
            poll_engine(1);
            got += recv_stream(s, stream_buf + got, sizeof stream_buf - got);
            size_t taken;
            int r = send_packet(s, pings + done, len - done, &taken);
            if (r == 0) {
                done += taken;
            }
        }
        poll_engine(20);
        got += recv_stream(s, stream_buf + got, sizeof stream_buf - got);
        reply r[70];
        CHECKF(decode(stream_buf, got, r, COUNT(r)) == 60, "%s: replies", s->name);
        for (int i = 0; i < 60; i++) {
            CHECKF(r[i].type == LP_TYPE_PONG && r[i].data_len == 40 && r[i].data_crc == crcs[i], "%s PONG %d", s->name, i);
        }
        CHECK(lp_device_counters()->tx_short_writes == 0 && lp_device_counters()->framing_errors == 0);
    }
}

/* Flow control on transmit: a host that sends but does not read fills the transmit ring; the
 * link then stops feeding the engine (no reply is ever cut short), the slots fill and OUT NAKs;
 * once the host reads, everything is answered. */
static void stream_tx_full(void)
{
    const stream_if *s = &streams[0];
    engine_boot();
    static uint8_t pings[40 * 1100];
    size_t len = 0;
    for (int i = 0; i < 40; i++) {
        size_t w = ping_wire(1000);
        memcpy(pings + len, wire, w);
        len += w;
    }
    size_t done = 0;
    bool blocked = false;
    for (int k = 0; k < 100000 && done < len; k++) {
        size_t taken;
        int r = send_packet(s, pings + done, len - done, &taken);
        if (r == 0) {
            done += taken;
            continue;
        }
        poll_engine(1);
        if (send_packet(s, pings + done, len - done, &taken) == 1) {
            blocked = true; /* the engine read nothing: the ring is full */
            break;
        }
        done += taken;
    }
    CHECK(blocked && done < len);
    CHECK(lp_device_counters()->tx_short_writes == 0);
    size_t got = 0;
    while (done < len) {
        got += recv_stream(s, stream_buf + got, sizeof stream_buf - got);
        poll_engine(1);
        size_t taken;
        if (send_packet(s, pings + done, len - done, &taken) == 0) {
            done += taken;
        }
    }
    for (int k = 0; k < 200; k++) {
        poll_engine(1);
        got += recv_stream(s, stream_buf + got, sizeof stream_buf - got);
    }
    reply r[48];
    size_t replies = decode(stream_buf, got, r, COUNT(r));
    CHECKF(replies == 40, "%zu replies", replies);
    for (size_t i = 0; i < replies && i < COUNT(r); i++) {
        CHECK(r[i].type == LP_TYPE_PONG && r[i].data_len == 1000);
    }
    CHECK(lp_device_counters()->tx_short_writes == 0);
}

/* Raw stream: a reply ending on a full packet gets a zero-length packet after it (5.8.3), so that
 * a host read larger than what came returns; HID reports are whole packets and never need one. */
static void stream_zlp(void)
{
    for (size_t k = 0; k < COUNT(streams); k++) {
        const stream_if *s = &streams[k];
        configure();
        size_t taken;
        CHECK(send_packet(s, (const uint8_t[]){0x00}, 1, &taken) == 0);
        uint8_t got[4];
        CHECK(lp_usb_link_read(got, sizeof got) == 1 && lp_usb_link_route() == s->iface);
        static uint8_t msg[300];
        for (size_t i = 0; i < sizeof msg; i++) {
            msg[i] = (uint8_t)(i | 1u);
        }
        size_t sizes[] = {128, 100, 64, 63, 126, 1};
        for (size_t t = 0; t < COUNT(sizes); t++) {
            CHECK(lp_usb_link_tx_done());
            CHECK(lp_usb_link_write(msg, sizes[t]) == sizes[t]);
            size_t total = 0, len;
            int packets = 0, zlps = 0;
            for (int p = 0; p < 20; p++) {
                uint8_t pkt[64];
                const bool done = lp_usb_link_tx_done(); /* what a drain before a reset waits for */
                int r = lp_usb_host_in(s->in, pkt, sizeof pkt, &len);
                CHECKF(done == (r == 1), "%s %zu: tx_done %d before an IN that gave %d", s->name, sizes[t], done, r);
                if (r == 1) {
                    break;
                }
                CHECK(r == 0);
                packets++;
                if (s->hid) {
                    CHECK(len == 64 && pkt[0] <= 63);
                    total += pkt[0];
                } else {
                    zlps += len == 0;
                    total += len;
                }
            }
            CHECKF(total == sizes[t], "%s %zu: %zu bytes", s->name, sizes[t], total);
            if (s->hid) {
                CHECK(packets == (int)((sizes[t] + 62) / 63) && zlps == 0);
            } else {
                int want_zlp = sizes[t] % 64 == 0;
                CHECKF(zlps == want_zlp && packets == (int)((sizes[t] + 63) / 64) + want_zlp, "%s %zu: %d packets, %d zlp",
                       s->name, sizes[t], packets, zlps);
            }
        }
    }
}

#if LP_USB_WITH_HID
/* SPEC section 6: a report whose count is over 63, or more than the report carries, drops the
 * partial packet and is counted and answered as one framing error; the next packet is fine. */
static void hid_framing(void)
{
    const stream_if *s = stream_of(LP_USB_LINK_HID);
    engine_boot();
    size_t n = hello_wire();
    CHECK(send_stream(s, wire, n, true));
    poll_engine(2);
    reply r[8];
    size_t got = recv_stream(s, stream_buf, sizeof stream_buf);
    CHECK(decode(stream_buf, got, r, COUNT(r)) == 1 && r[0].type == LP_TYPE_INFO);
    /* Half a HELLO, a bad report, a whole HELLO. */
    n = hello_wire();
    uint8_t report[64];
    lp_hid_pack(report, wire, n / 2);
    CHECK(lp_usb_host_out(s->out, report, 64) == 0);
    memset(report, 0, sizeof report);
    report[0] = 64;
    CHECK(lp_usb_host_out(s->out, report, 64) == 0);
    uint16_t seq = host_seq;
    n = hello_wire();
    CHECK(send_stream(s, wire, n, true));
    poll_engine(4);
    got = recv_stream(s, stream_buf, sizeof stream_buf);
    CHECK(decode(stream_buf, got, r, COUNT(r)) == 2);
    CHECK(r[0].type == LP_TYPE_NAK && r[0].error == LP_ERR_FRAMING && r[0].acked == 0);
    CHECK(r[1].type == LP_TYPE_INFO);
    (void)seq;
    CHECK(lp_usb_get_counters()->hid_framing == 1 && lp_device_counters()->framing_errors == 1);
    /* A short report claiming more bytes than it has. */
    report[0] = 10;
    CHECK(lp_usb_host_out(s->out, report, 5) == 0);
    poll_engine(2);
    got = recv_stream(s, stream_buf, sizeof stream_buf);
    CHECK(decode(stream_buf, got, r, COUNT(r)) == 1 && r[0].type == LP_TYPE_NAK && r[0].error == LP_ERR_FRAMING);
    CHECK(lp_usb_get_counters()->hid_framing == 2 && lp_device_counters()->framing_errors == 2);
    /* Keep-alives carry nothing. */
    memset(report, 0, sizeof report);
    for (int i = 0; i < 40; i++) {
        CHECK(lp_usb_host_out(s->out, report, 64) == 0);
    }
    poll_engine(2);
    CHECK(recv_stream(s, stream_buf, sizeof stream_buf) == 0);
}

/* The bootloader on the same link: a bad HID report is a framing error there too (lp_boot.c),
 * and its replies come back on HID. */
static void boot_hid_break(void)
{
    const stream_if *s = stream_of(LP_USB_LINK_HID);
    lp_host_flash_clear();
    lp_host_clock_virtual(1000);
    configure();
    lp_boot_init();
    lp_decoder_init(&reply_dec, reply_storage, sizeof reply_storage);
    host_seq = 1;
    size_t n = hello_wire();
    CHECK(send_stream(s, wire, n, false));
    uint8_t report[64] = {64};
    CHECK(lp_usb_host_out(s->out, report, 64) == 0);
    for (int i = 0; i < 4; i++) {
        lp_boot_poll();
    }
    reply r[8];
    size_t got = recv_stream(s, stream_buf, sizeof stream_buf);
    CHECK(decode(stream_buf, got, r, COUNT(r)) == 2);
    CHECK(r[0].type == LP_TYPE_INFO && r[1].type == LP_TYPE_NAK && r[1].error == LP_ERR_FRAMING);
}
#endif

/* A bus reset in the middle of a packet: the rings are emptied, the host enumerates again, sends
 * its flush (SPEC section 1) and is answered. */
static void stream_bus_reset(void)
{
    const stream_if *s = &streams[0];
    engine_boot();
    size_t n = hello_wire();
    size_t taken;
    CHECK(send_packet(s, wire, n / 2, &taken) == 0);
    lp_usb_host_bus_reset();
    poll_engine(2);
    CHECK(lp_usb_link_route() == LP_USB_LINK_NONE);
    to_address(12);
    CHECK(ctl(0x00, LP_USB_REQ_SET_CONFIGURATION, 1, 0) == 0);
    static const uint8_t flush = 0;
    n = hello_wire();
    CHECK(send_stream(s, &flush, 1, true) && send_stream(s, wire, n, true));
    poll_engine(4);
    reply r[8];
    size_t got = recv_stream(s, stream_buf, sizeof stream_buf);
    size_t k = decode(stream_buf, got, r, COUNT(r));
    CHECK(k >= 1 && r[k - 1].type == LP_TYPE_INFO);
}

int main(int argc, char **argv)
{
    static const lp_suite suites[] = {
        {"powered_default", powered_default},
        {"address", address},
        {"configuration", configuration},
        {"status", status},
        {"halt", halt},
        {"halt_keeps_data", halt_keeps_data},
        {"interfaces", interfaces},
        {"descriptors", descriptors},
        {"zlp", zlp},
        {"control_protocol", control_protocol},
        {"unsupported_stall", unsupported_stall},
#if LP_USB_WITH_CDC
        {"cdc_requests", cdc_requests},
#endif
#if LP_USB_WITH_HID
        {"hid_requests", hid_requests},
        {"hid_framing", hid_framing},
        {"boot_hid_break", boot_hid_break},
#endif
#if LP_USB_WITH_VENDOR
        {"msos20", msos20},
#endif
        {"stream_each_interface", stream_each_interface},
        {"stream_switch", stream_switch},
        {"stream_out_nak", stream_out_nak},
        {"stream_tx_full", stream_tx_full},
        {"stream_zlp", stream_zlp},
        {"stream_bus_reset", stream_bus_reset},
    };
    return lp_test_main(argc, argv, suites, COUNT(suites));
}
