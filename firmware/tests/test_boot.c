/* The bootloader (src/boot: lp_image, lp_boot, lp_boot_slot) and the application's side of the
 * firmware update (lp_device.c) on the host port: requests are encoded with the C codec and written
 * to the in-memory pipe, the bootloader (or the core) is polled, and the replies are decoded and
 * checked field by field against protocol/SPEC.md section 8. The flash is the port's in-RAM flash
 * (the STM32F4's sector sizes), read back with lp_port_flash_read to check what the replies claim.
 * One suite per ctest test. */
#include <stdlib.h>

#include "lp_boot.h"
#include "lp_cobs.h"
#include "lp_core.h"
#include "lp_crc32.h"
#include "lp_decoder.h"
#include "lp_display_double.h"
#include "lp_frames.h"
#include "lp_host.h"
#include "lp_image.h"
#include "lp_messages.h"
#include "lp_packet.h"
#include "lp_port.h"
#include "lp_test.h"

#define COUNT(a) (sizeof(a) / sizeof((a)[0]))
#define NO_FRAME 0xFFFFu
#define W LP_BOOT_WRITE_WINDOW
#define CHUNK (LP_BOOT_MAX_PAYLOAD - LP_UPDATE_FLASH_WRITE_OVERHEAD)
#define SLOT_BYTES (LP_HOST_FLASH_SIZE - 16u * 1024u) /* SPEC: the host port's slot, 992 KB */
#define LAYOUT_ID 0x0E9EF8ACu

static uint32_t rng_state = 0x2468ACEu;
static uint32_t rnd(void) { return lp_test_xorshift32(&rng_state); }

/* ---- images ---- */

static void put16(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static void put32(uint8_t *p, uint32_t v)
{
    put16(p, v);
    put16(p + 2, v >> 16);
}

/* A .lpfw header written here from FIRMWARE_IMAGE.md's table, independently of lp_image.c. */
typedef struct {
    uint32_t magic;
    uint16_t format_version, header_size, board_id, flags;
    uint32_t layout_id, firmware_version, payload_size, payload_crc, load_address;
} header_fields;

static void write_header(uint8_t out[36], const header_fields *f)
{
    put32(out, f->magic);
    put16(out + 4, f->format_version);
    put16(out + 6, f->header_size);
    put16(out + 8, f->board_id);
    put16(out + 10, f->flags);
    put32(out + 12, f->layout_id);
    put32(out + 16, f->firmware_version);
    put32(out + 20, f->payload_size);
    put32(out + 24, f->payload_crc);
    put32(out + 28, f->load_address);
    put32(out + 32, lp_crc32_update(0, out, 32));
}

#define MAX_IMAGE (300u * 1024u)
typedef struct {
    uint8_t payload[MAX_IMAGE];
    uint32_t size;
    header_fields f;
    uint8_t header[36];
} image;

static image img_a, img_b;

/* An image for this board (host port: board 1, load address 0) of size bytes; seeded content
 * with runs of 0x00 and 0xFF, so that erased and zero bytes are both in it. */
static void make_image(image *im, uint32_t size, uint32_t version, uint32_t seed)
{
    CHECK(size <= MAX_IMAGE);
    uint32_t s = seed | 1u;
    for (uint32_t i = 0; i < size; i++) {
        uint32_t r = lp_test_xorshift32(&s);
        im->payload[i] = (i / 700u) % 5u == 1u ? 0xFFu : (i / 900u) % 7u == 2u ? 0x00u : (uint8_t)r;
    }
    im->size = size;
    im->f = (header_fields){0x5746504Cu, 1, 36, 1, 0, LAYOUT_ID, version, size,
                            lp_crc32_update(0, im->payload, size), 0};
    write_header(im->header, &im->f);
}

/* ---- flash as the test sees it ---- */

static uint32_t record_at(void)
{
    uint32_t off, size;
    CHECK(lp_port_flash_sector(0, &off, &size));
    return off;
}

static uint32_t slot_at(void)
{
    uint32_t off, size;
    CHECK(lp_port_flash_sector(0, &off, &size));
    return off + size;
}

static uint32_t flash_crc(uint32_t at, uint32_t len)
{
    static uint8_t buf[128 * 1024];
    CHECK(len <= sizeof buf && lp_port_flash_read(at, buf, len) == 0);
    return lp_crc32_update(0, buf, len);
}

static bool flash_erased(uint32_t at, uint32_t len)
{
    uint8_t b[256];
    for (uint32_t done = 0; done < len; done += sizeof b) {
        uint32_t n = len - done < sizeof b ? len - done : (uint32_t)sizeof b;
        CHECK(lp_port_flash_read(at + done, b, n) == 0);
        for (uint32_t i = 0; i < n; i++) {
            if (b[i] != 0xFF) {
                return false;
            }
        }
    }
    return true;
}

/* Clears one bit of the flash byte at offset (NOR: a write can only clear): a one-bit change. */
static void clear_a_bit(uint32_t at)
{
    uint8_t b;
    CHECK(lp_port_flash_read(at, &b, 1) == 0);
    if (b == 0) { /* nothing to clear here: the next byte that has a 1 */
        for (;; at++) {
            CHECK(lp_port_flash_read(at, &b, 1) == 0);
            if (b != 0) {
                break;
            }
        }
    }
    uint8_t lower = (uint8_t)(b & (b - 1u));
    CHECK(lp_port_flash_write(at, &lower, 1) == 0);
}

/* Puts an image in place the way a debugger would: the sectors it covers erased, payload and
 * record written, without the bootloader. */
static void install_direct(const image *im)
{
    uint32_t off, size;
    CHECK(lp_port_flash_sector(0, &off, &size) && lp_port_flash_erase(off, size) == 0);
    for (uint32_t i = 1; lp_port_flash_sector(i, &off, &size); i++) {
        if (off - slot_at() < im->size) {
            CHECK(lp_port_flash_erase(off, size) == 0);
        }
    }
    CHECK(lp_port_flash_write(slot_at(), im->payload, im->size) == 0);
    CHECK(lp_port_flash_write(record_at(), im->header, 36) == 0);
}

/* ---- the host side ---- */

static uint16_t host_seq;
static lp_decoder reply_dec;
static uint8_t reply_storage[LP_MAX_PACKET(LP_BOOT_MAX_PAYLOAD)];
static uint8_t wire[LP_WIRE_MAX(LP_BOOT_MAX_PAYLOAD + 64)];
static bool app_mode; /* poll the application (lp_core) instead of the bootloader */

static void poll_all(void)
{
    for (int i = 0; i < 10000 && lp_host_pipe_unread() > 0; i++) {
        if (app_mode) {
            lp_core_poll();
        } else {
            lp_boot_poll();
        }
    }
    CHECK(lp_host_pipe_unread() == 0);
}

static void host_reset(void)
{
    lp_decoder_init(&reply_dec, reply_storage, sizeof reply_storage);
    uint8_t b = 0xAA;
    CHECK(lp_host_pipe_recv(&b, 1) == 1 && b == 0x00); /* the boot flush */
    host_seq = 100;
}

static void ports_fresh(void)
{
    lp_host_on_reset(NULL);
    lp_host_set_link_pipe();
    lp_host_clock_virtual(1000);
    (void)lp_port_take_boot_request();
    (void)lp_host_take_start_request();
}

/* A board with a bootloader, in the bootloader, flash as it is (erase it with lp_host_flash_clear). */
static void start_bootloader(void)
{
    ports_fresh();
    lp_host_set_has_bootloader(1);
    app_mode = false;
    lp_boot_init();
    host_reset();
}

static void start_application(int has_bootloader)
{
    ports_fresh();
    lp_host_set_has_bootloader(has_bootloader);
    app_mode = true;
    lp_core_init();
    host_reset();
}

static void send_raw(const uint8_t *bytes, size_t n) { CHECK(lp_host_pipe_send(bytes, n) == n); }

static uint16_t send_msg(const lp_msg *m)
{
    size_t n = lp_msg_encode_packet(m, host_seq, wire, sizeof wire);
    CHECK(n > 0);
    send_raw(wire, n);
    return host_seq++;
}

/* A packet with any payload (wrong lengths, unknown types). */
static uint16_t send_packet(uint8_t type, const uint8_t *payload, size_t len)
{
    size_t n = lp_packet_encode(type, host_seq, payload, len, wire, sizeof wire);
    CHECK(n > 0);
    send_raw(wire, n);
    return host_seq++;
}

static uint16_t send_empty(uint8_t type) { return send_packet(type, NULL, 0); }

static bool next_reply(lp_msg *r, uint16_t *seq)
{
    uint8_t b;
    while (lp_host_pipe_recv(&b, 1) == 1) {
        lp_decode_result res = lp_decoder_push(&reply_dec, b);
        if (res == LP_DEC_PACKET) {
            const lp_packet *p = lp_decoder_packet(&reply_dec);
            CHECK(lp_msg_decode(p->type, p->payload, p->payload_len, r) == LP_OK);
            if (seq != NULL) {
                *seq = p->seq;
            }
            return true;
        }
        CHECKF(res == LP_DEC_NONE, "reply stream error %d", (int)res);
    }
    return false;
}

static bool no_reply(void)
{
    lp_msg r;
    bool none = !next_reply(&r, NULL);
    CHECKF(none, "unexpected reply type 0x%02x", r.type);
    return none;
}

static uint8_t credits(void) { return app_mode ? (uint8_t)LP_FRAME_BUFFERS : (uint8_t)W; }

static void expect_ack(uint16_t seq, uint8_t type)
{
    lp_msg r;
    CHECK(next_reply(&r, NULL));
    CHECKF(r.type == LP_TYPE_ACK, "got 0x%02x (nak error %u) for type 0x%02x", r.type,
           r.type == LP_TYPE_NAK ? r.nak.error : 0u, type);
    CHECKF(r.ack.acked_seq == seq && r.ack.acked_type == type && r.ack.credits == credits() &&
               r.ack.frame_id == NO_FRAME,
           "ack seq %u type 0x%02x credits %u frame %u", r.ack.acked_seq, r.ack.acked_type, r.ack.credits,
           r.ack.frame_id);
}

static void expect_nak(uint16_t seq, uint8_t type, uint8_t error)
{
    lp_msg r;
    CHECK(next_reply(&r, NULL));
    CHECKF(r.type == LP_TYPE_NAK, "got 0x%02x (wanted NAK %u for type 0x%02x)", r.type, error, type);
    CHECKF(r.nak.acked_seq == seq && r.nak.acked_type == type && r.nak.error == error &&
               r.nak.credits == credits() && r.nak.frame_id == NO_FRAME,
           "nak seq %u type 0x%02x error %u credits %u frame %u; wanted seq %u type 0x%02x error %u",
           r.nak.acked_seq, r.nak.acked_type, r.nak.error, r.nak.credits, r.nak.frame_id, seq, type, error);
}

/* Sends one request, polls, and expects its ACK or NAK (error 0: ACK). */
static void request(const lp_msg *m, uint8_t error)
{
    uint16_t s = send_msg(m);
    poll_all();
    if (error == 0) {
        expect_ack(s, m->type);
    } else {
        expect_nak(s, m->type, error);
    }
}

static void request_empty(uint8_t type, uint8_t error)
{
    lp_msg m = {.type = type};
    request(&m, error);
}

static lp_msg_info hello(void)
{
    lp_msg m = {.type = LP_TYPE_HELLO};
    m.hello.host_version = 1;
    send_msg(&m);
    poll_all();
    lp_msg r;
    CHECK(next_reply(&r, NULL) && r.type == LP_TYPE_INFO);
    return r.info;
}

static lp_msg_stats get_stats(void)
{
    send_empty(LP_TYPE_GET_STATS);
    poll_all();
    lp_msg r;
    CHECK(next_reply(&r, NULL) && r.type == LP_TYPE_STATS);
    return r.stats;
}

static lp_msg begin_msg(const uint8_t *header, size_t len)
{
    lp_msg m = {.type = LP_TYPE_UPDATE_BEGIN};
    m.update_begin.data = header;
    m.update_begin.data_len = len;
    return m;
}

static lp_msg erase_msg(uint32_t offset)
{
    lp_msg m = {.type = LP_TYPE_FLASH_ERASE};
    m.flash_erase.offset = offset;
    return m;
}

static lp_msg write_msg(uint32_t offset, const uint8_t *data, size_t len)
{
    lp_msg m = {.type = LP_TYPE_FLASH_WRITE};
    m.flash_write.offset = offset;
    m.flash_write.data_crc = lp_crc32_update(0, data, len);
    m.flash_write.data = data;
    m.flash_write.data_len = len;
    return m;
}

/* FLASH_WRITEs of [offset, offset + len) of data, one at a time, each expecting error (0: ACK). */
static void write_range(uint32_t offset, const uint8_t *data, uint32_t len, uint8_t error)
{
    for (uint32_t done = 0; done < len;) {
        uint32_t n = len - done < CHUNK ? len - done : CHUNK;
        lp_msg m = write_msg(offset + done, data + done, n);
        request(&m, error);
        done += n;
    }
}

/* SLOT for GET_SLOT(first); the entries copied out (the reply's tail lives in the decoder). */
typedef struct {
    lp_msg_slot slot;
    lp_slot_sector sectors[LP_UPDATE_SLOT_SECTORS_PER_REPLY];
} slot_reply;

static slot_reply get_slot(uint16_t first)
{
    lp_msg m = {.type = LP_TYPE_GET_SLOT};
    m.get_slot.first = first;
    uint16_t s = send_msg(&m);
    poll_all();
    lp_msg r;
    slot_reply out;
    memset(&out, 0, sizeof out);
    CHECK(next_reply(&r, NULL));
    CHECKF(r.type == LP_TYPE_SLOT, "got 0x%02x", r.type);
    if (r.type != LP_TYPE_SLOT) {
        return out;
    }
    out.slot = r.slot;
    CHECK(r.slot.acked_seq == s);
    CHECK(r.slot.sectors_count <= LP_UPDATE_SLOT_SECTORS_PER_REPLY);
    for (size_t i = 0; i < r.slot.sectors_count && i < COUNT(out.sectors); i++) {
        out.sectors[i] = lp_msg_slot_sector(&r.slot, i);
    }
    out.slot.sectors = NULL;
    return out;
}

/* The whole slot as SLOT lists it, paging from first + k. */
typedef struct {
    uint32_t count;
    lp_slot_sector s[16];
} slot_list;

static slot_list list_slot(void)
{
    slot_list l = {0, {{0, 0, 0}}};
    uint16_t first = 0;
    for (int pages = 0; pages < 4; pages++) {
        slot_reply r = get_slot(first);
        CHECK(r.slot.first == first && r.slot.slot_size == SLOT_BYTES);
        for (size_t i = 0; i < r.slot.sectors_count && l.count < COUNT(l.s); i++) {
            l.s[l.count++] = r.sectors[i];
        }
        if (r.slot.sectors_count == 0 || l.count >= r.slot.sector_count) {
            break;
        }
        first = (uint16_t)(first + r.slot.sectors_count);
    }
    return l;
}

/* The update sequence of SPEC section 8 (steps 3-5 without BOOT) for im: sectors the image covers
 * and whose CRC differs from the image padded with 0xFF are erased and written in chunks, W
 * FLASH_WRITEs in flight: each time W are sent before the bootloader polls, and all W ACKs are
 * checked. Returns the number of sectors written. */
static uint32_t update(const image *im)
{
    slot_list l = list_slot();
    CHECK(l.count == 10);
    lp_msg m = begin_msg(im->header, 36);
    request(&m, 0);
    uint32_t written = 0;
    static uint8_t padded[128 * 1024];
    for (uint32_t i = 0; i < l.count; i++) {
        uint32_t off = l.s[i].offset, size = l.s[i].size;
        if (off >= im->size) {
            break;
        }
        uint32_t n = im->size - off < size ? im->size - off : size;
        memset(padded, 0xFF, size);
        memcpy(padded, im->payload + off, n);
        if (lp_crc32_update(0, padded, size) == l.s[i].crc) {
            continue; /* already there: skip identical */
        }
        written++;
        m = erase_msg(off);
        request(&m, 0);
        CHECK(flash_erased(slot_at() + off, size));
        uint16_t seqs[W];
        unsigned inflight = 0;
        for (uint32_t at = off; at < off + n;) {
            uint32_t len = off + n - at < CHUNK ? off + n - at : CHUNK;
            m = write_msg(at, im->payload + at, len);
            seqs[inflight++] = send_msg(&m);
            at += len;
            if (inflight == W || at == off + n) {
                poll_all();
                for (unsigned k = 0; k < inflight; k++) {
                    expect_ack(seqs[k], LP_TYPE_FLASH_WRITE);
                }
                inflight = 0;
            }
        }
    }
    request_empty(LP_TYPE_UPDATE_VERIFY, 0);
    return written;
}

static void check_state(lp_image_state want, const image *im)
{
    lp_image_header rec;
    lp_image_state got = lp_image_slot_state(&rec);
    CHECKF(got == want, "slot state %d, wanted %d", (int)got, (int)want);
    if (im != NULL && want != LP_IMAGE_NONE) {
        CHECK(rec.firmware_version == im->f.firmware_version && rec.payload_size == im->size &&
              rec.payload_crc == im->f.payload_crc && rec.layout_id == im->f.layout_id && rec.board_id == 1 &&
              rec.load_address == 0);
    }
}

/* ---- lp_image ---- */

static void image_header(void)
{
    lp_host_flash_clear();
    make_image(&img_a, 1000, 0x010203, 1);
    lp_image_header h;
    memset(&h, 0, sizeof h);
    CHECK(lp_image_header_parse(img_a.header, 36, &h) == LP_IMAGE_HEADER_OK);
    CHECK(h.board_id == 1 && h.layout_id == LAYOUT_ID && h.firmware_version == 0x010203 && h.payload_size == 1000 &&
          h.payload_crc == img_a.f.payload_crc && h.load_address == 0);
    /* Every single bit flip is refused (the header CRC catches what the field checks do not). */
    for (unsigned bit = 0; bit < 36 * 8; bit++) {
        uint8_t b[36];
        memcpy(b, img_a.header, 36);
        b[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        lp_image_header out = {7, 7, 7, 7, 7, 7};
        CHECKF(lp_image_header_parse(b, 36, &out) != LP_IMAGE_HEADER_OK, "bit %u", bit);
        CHECK(out.board_id == 7 && out.payload_size == 7); /* untouched unless OK */
    }
    /* Each field wrong with a correct header CRC: the reason. */
    struct {
        const char *what;
        header_fields f;
        lp_image_header_result want;
    } cases[] = {
        {"magic", img_a.f, LP_IMAGE_HEADER_BAD},       {"format_version", img_a.f, LP_IMAGE_HEADER_BAD},
        {"header_size", img_a.f, LP_IMAGE_HEADER_BAD}, {"flags", img_a.f, LP_IMAGE_HEADER_BAD},
        {"board_id", img_a.f, LP_IMAGE_HEADER_BOARD},  {"load_address", img_a.f, LP_IMAGE_HEADER_ADDRESS},
        {"payload 0", img_a.f, LP_IMAGE_HEADER_SIZE_BAD}, {"payload > slot", img_a.f, LP_IMAGE_HEADER_SIZE_BAD},
        {"payload = slot", img_a.f, LP_IMAGE_HEADER_OK},
    };
    cases[0].f.magic = 0x5746504Du;
    cases[1].f.format_version = 2;
    cases[2].f.header_size = 40;
    cases[3].f.flags = 1;
    cases[4].f.board_id = 2;
    cases[5].f.load_address = 0x0800C000u; /* the STM32F4 slot's, not the host port's 0 */
    cases[6].f.payload_size = 0;
    cases[7].f.payload_size = SLOT_BYTES + 1u;
    cases[8].f.payload_size = SLOT_BYTES;
    for (size_t i = 0; i < COUNT(cases); i++) {
        uint8_t b[36];
        write_header(b, &cases[i].f);
        lp_image_header_result got = lp_image_header_parse(b, 36, &h);
        CHECKF(got == cases[i].want, "%s: %d, wanted %d", cases[i].what, (int)got, (int)cases[i].want);
    }
    /* The board's own checks come after the format's: another board's header with a bad CRC is BAD. */
    header_fields other = img_a.f;
    other.board_id = 2;
    uint8_t b[37];
    write_header(b, &other);
    b[33] ^= 1;
    CHECK(lp_image_header_parse(b, 36, &h) == LP_IMAGE_HEADER_BAD);
    /* Length: exactly 36. */
    memcpy(b, img_a.header, 36);
    b[36] = 0;
    CHECK(lp_image_header_parse(b, 35, &h) == LP_IMAGE_HEADER_BAD);
    CHECK(lp_image_header_parse(b, 37, &h) == LP_IMAGE_HEADER_BAD);
    CHECK(lp_image_header_parse(NULL, 0, &h) == LP_IMAGE_HEADER_BAD);
}

static void image_state(void)
{
    lp_host_flash_clear();
    check_state(LP_IMAGE_NONE, NULL);
    lp_image_header rec = {9, 9, 9, 9, 9, 9};
    CHECK(lp_image_slot_state(&rec) == LP_IMAGE_NONE && rec.board_id == 9);
    CHECK(lp_image_slot_state(NULL) == LP_IMAGE_NONE);
    /* A payload that spans several sectors, ending inside one. */
    make_image(&img_a, 150001, 0x000203, 2);
    install_direct(&img_a);
    check_state(LP_IMAGE_VALID, &img_a);
    CHECK(lp_image_slot_state(NULL) == LP_IMAGE_VALID);
    /* One payload byte changed, anywhere: INVALID, with the record still reported. */
    const uint32_t where[] = {0, 16383, 16384, 77777, 150000};
    for (size_t i = 0; i < COUNT(where); i++) {
        install_direct(&img_a);
        clear_a_bit(slot_at() + where[i]);
        check_state(LP_IMAGE_INVALID, &img_a);
    }
    /* Bytes past payload_size do not count. */
    install_direct(&img_a);
    clear_a_bit(slot_at() + 150001 + 10);
    check_state(LP_IMAGE_VALID, &img_a);
    /* A record that does not parse is no record: one header bit, or another board's header. */
    install_direct(&img_a);
    clear_a_bit(record_at() + 20);
    check_state(LP_IMAGE_NONE, NULL);
    image other = img_a;
    other.f.board_id = 2;
    write_header(other.header, &other.f);
    install_direct(&other);
    check_state(LP_IMAGE_NONE, NULL);
    /* The CRC over the slot agrees with one over the flash read back. */
    install_direct(&img_a);
    uint32_t crc = 0;
    CHECK(lp_image_slot_crc(0, img_a.size, &crc) == 0 && crc == img_a.f.payload_crc);
    CHECK(lp_image_slot_crc(16384, 65536, &crc) == 0 && crc == flash_crc(slot_at() + 16384, 65536));
    CHECK(lp_image_slot_crc(0, SLOT_BYTES + 1u, &crc) == -1 && lp_image_slot_crc(SLOT_BYTES, 1, &crc) == -1);
    CHECK(lp_image_slot_crc(SLOT_BYTES, 0, &crc) == 0 && crc == 0);
}

static void slot_geometry(void)
{
    CHECK(lp_image_slot_size() == SLOT_BYTES && lp_image_slot_base() == 16384u);
    uint32_t off = 0, size = 0;
    lp_image_record_sector(&off, &size);
    CHECK(off == 0 && size == 16384);
    CHECK(lp_image_slot_sector_count() == LP_HOST_FLASH_SECTORS - 1u);
    uint32_t expect = 0;
    static const uint32_t kb[] = {16, 16, 64, 128, 128, 128, 128, 128, 128, 128};
    for (uint32_t i = 0; i < COUNT(kb); i++) {
        CHECK(lp_image_slot_sector(i, &off, &size));
        CHECKF(off == expect && size == kb[i] * 1024u, "sector %u at %u size %u", i, off, size);
        expect += size;
    }
    CHECK(expect == SLOT_BYTES && !lp_image_slot_sector(10, &off, &size) && !lp_image_slot_sector(UINT32_MAX, &off, &size));
}

/* ---- the bootloader ---- */

static void update_sequence(void)
{
    lp_host_flash_clear();
    start_bootloader();
    lp_msg_info info = hello();
    CHECK(info.protocol_version == 1 && info.flags == 3 && info.board_id == 1 &&
          info.firmware_version == LP_BOOT_VERSION && info.layout_id == 0);
    CHECK(info.cells_per_module == 0 && info.module_count == 0 && info.pixel_formats == 0 &&
          info.max_bit_depth == 0 && info.channels == 0);
    CHECK(info.max_payload == LP_BOOT_MAX_PAYLOAD && info.frame_buffers == W && LP_BOOT_MAX_PAYLOAD == 1032u && W == 3u);
    /* 200003 bytes: slot sectors 0-2 whole (96 KB), sector 3 in part, chunks not a divisor of it. */
    make_image(&img_a, 200003, 0x000300, 3);
    CHECK(update(&img_a) == 4);
    check_state(LP_IMAGE_VALID, &img_a);
    /* What is in flash is the image, byte for byte, and SLOT's CRCs are those of the flash. */
    static uint8_t back[MAX_IMAGE];
    CHECK(lp_port_flash_read(slot_at(), back, img_a.size) == 0 && memcmp(back, img_a.payload, img_a.size) == 0);
    slot_list l = list_slot();
    for (uint32_t i = 0; i < l.count; i++) {
        CHECKF(l.s[i].crc == flash_crc(slot_at() + l.s[i].offset, l.s[i].size), "sector %u", i);
    }
    info = hello();
    CHECK(info.layout_id == LAYOUT_ID && info.flags == 3);
    /* The same image again writes nothing (skip identical), and verifies again. */
    CHECK(update(&img_a) == 0);
    check_state(LP_IMAGE_VALID, &img_a);
    /* A new image differing in one sector only rewrites that one. */
    img_b = img_a;
    img_b.payload[40000] ^= 0x5A;
    img_b.f.firmware_version = 0x000301;
    img_b.f.payload_crc = lp_crc32_update(0, img_b.payload, img_b.size);
    write_header(img_b.header, &img_b.f);
    CHECK(update(&img_b) == 1);
    check_state(LP_IMAGE_VALID, &img_b);
    /* BOOT hands over once its ACK is out. */
    uint16_t s = send_empty(LP_TYPE_BOOT);
    poll_all();
    CHECK(lp_host_take_start_request());
    expect_ack(s, LP_TYPE_BOOT);
    CHECK(no_reply());
    /* The STATS of a clean session. */
    start_bootloader();
    lp_host_clock_advance_us(2500000);
    lp_msg_stats st = get_stats();
    CHECK(st.crc_errors == 0 && st.framing_errors == 0 && st.naks_sent == 0 && st.uptime_ms >= 2500 &&
          st.uptime_ms < 2600 && st.credits == W && st.frames_received == 0 && st.bit_depth == 0);
}

static void get_slot_suite(void)
{
    lp_host_flash_clear();
    start_bootloader();
    slot_reply r = get_slot(0);
    CHECK(r.slot.slot_size == SLOT_BYTES && r.slot.image_state == 0 && r.slot.image_version == 0 &&
          r.slot.image_layout_id == 0 && r.slot.sector_count == 10 && r.slot.first == 0 && r.slot.sectors_count == 10);
    for (uint32_t i = 0; i < 10; i++) {
        uint32_t off, size;
        CHECK(lp_image_slot_sector(i, &off, &size));
        CHECK(r.sectors[i].offset == off && r.sectors[i].size == size &&
              r.sectors[i].crc == flash_crc(slot_at() + off, size));
    }
    /* Paging: from any first, the rest; past the end, none. */
    r = get_slot(7);
    CHECK(r.slot.first == 7 && r.slot.sectors_count == 3 && r.sectors[0].offset == (16u + 16u + 64u + 4u * 128u) * 1024u);
    r = get_slot(10);
    CHECK(r.slot.first == 10 && r.slot.sectors_count == 0 && r.slot.sector_count == 10);
    r = get_slot(0xFFFF);
    CHECK(r.slot.sectors_count == 0 && r.slot.first == 0xFFFF);
    /* A valid record: state 1 with its version and layout; an altered payload: state 2. */
    make_image(&img_a, 5000, 0x000400, 4);
    install_direct(&img_a);
    r = get_slot(0);
    CHECK(r.slot.image_state == 1 && r.slot.image_version == 0x000400 && r.slot.image_layout_id == LAYOUT_ID);
    CHECK(r.sectors[0].crc == flash_crc(slot_at(), 16384));
    clear_a_bit(slot_at() + 4999);
    r = get_slot(0);
    CHECK(r.slot.image_state == 2 && r.slot.image_version == 0x000400 && r.slot.image_layout_id == LAYOUT_ID);
    CHECK(r.sectors[0].crc == flash_crc(slot_at(), 16384));
    /* GET_SLOT one byte short (longer is read: SPEC Conventions). */
    static const uint8_t one[1] = {0};
    uint16_t s = send_packet(LP_TYPE_GET_SLOT, one, 1);
    poll_all();
    expect_nak(s, LP_TYPE_GET_SLOT, LP_ERR_BAD_LENGTH);
}

static void naks_begin(void)
{
    lp_host_flash_clear();
    make_image(&img_a, 3000, 0x000100, 5);
    install_direct(&img_a); /* refusals must leave it in place */
    start_bootloader();
    struct {
        const char *what;
        header_fields f;
        uint8_t error;
    } cases[] = {
        {"magic", img_a.f, LP_ERR_BAD_VALUE},         {"format", img_a.f, LP_ERR_BAD_VALUE},
        {"header size", img_a.f, LP_ERR_BAD_VALUE},   {"flags", img_a.f, LP_ERR_BAD_VALUE},
        {"board", img_a.f, LP_ERR_WRONG_BOARD},       {"address", img_a.f, LP_ERR_BAD_VALUE},
        {"empty", img_a.f, LP_ERR_TOO_LARGE},         {"larger than the slot", img_a.f, LP_ERR_TOO_LARGE},
    };
    cases[0].f.magic = 0x4C50465Au;
    cases[1].f.format_version = 0;
    cases[2].f.header_size = 32;
    cases[3].f.flags = 0x8000;
    cases[4].f.board_id = 2;
    cases[5].f.load_address = 0x0800C000u; /* the STM32F4 slot's, not the host port's 0 */
    cases[6].f.payload_size = 0;
    cases[7].f.payload_size = SLOT_BYTES + 4u;
    for (size_t i = 0; i < COUNT(cases); i++) {
        uint8_t h[36];
        write_header(h, &cases[i].f);
        lp_msg m = begin_msg(h, 36);
        uint16_t s = send_msg(&m);
        poll_all();
        expect_nak(s, LP_TYPE_UPDATE_BEGIN, cases[i].error);
        check_state(LP_IMAGE_VALID, &img_a);
    }
    /* A header CRC that does not match: BAD_VALUE, also for another board's header (order). */
    uint8_t h[36];
    memcpy(h, img_a.header, 36);
    h[35] ^= 0x80;
    lp_msg m = begin_msg(h, 36);
    request(&m, LP_ERR_BAD_VALUE);
    header_fields other = img_a.f;
    other.board_id = 2;
    write_header(h, &other);
    h[32] ^= 1;
    m = begin_msg(h, 36);
    request(&m, LP_ERR_BAD_VALUE);
    /* Not 36 bytes: BAD_LENGTH. */
    uint8_t longer[37];
    memcpy(longer, img_a.header, 36);
    longer[36] = 0;
    m = begin_msg(longer, 37);
    request(&m, LP_ERR_BAD_LENGTH);
    m = begin_msg(img_a.header, 35);
    request(&m, LP_ERR_BAD_LENGTH);
    m = begin_msg(NULL, 0);
    request(&m, LP_ERR_BAD_LENGTH);
    check_state(LP_IMAGE_VALID, &img_a);
    /* Accepted: the record sector is erased at once; a refused UPDATE_BEGIN after it ends the
     * session (the next write gets NO_UPDATE). */
    m = begin_msg(img_a.header, 36);
    request(&m, 0);
    CHECK(flash_erased(record_at(), 16384));
    check_state(LP_IMAGE_NONE, NULL);
    m = begin_msg(h, 36);
    request(&m, LP_ERR_BAD_VALUE);
    static const uint8_t d[4] = {1, 2, 3, 4};
    m = write_msg(0, d, 4);
    request(&m, LP_ERR_NO_UPDATE);
    /* ... and so does one of the wrong length. */
    m = begin_msg(img_a.header, 36);
    request(&m, 0);
    m = begin_msg(longer, 37);
    request(&m, LP_ERR_BAD_LENGTH);
    m = write_msg(0, d, 4);
    request(&m, LP_ERR_NO_UPDATE);
    /* Sizes at the limit: the whole slot is fine. */
    header_fields whole = img_a.f;
    whole.payload_size = SLOT_BYTES;
    write_header(h, &whole);
    m = begin_msg(h, 36);
    request(&m, 0);
}

static void naks_erase(void)
{
    lp_host_flash_clear();
    make_image(&img_a, 3000, 0x000100, 6);
    install_direct(&img_a);
    start_bootloader();
    /* Checked in the order of the spec: not a sector start (BAD_OFFSET) before NO_UPDATE. */
    lp_msg m = erase_msg(0x4000);
    request(&m, LP_ERR_NO_UPDATE);
    m = erase_msg(0x100);
    request(&m, LP_ERR_BAD_OFFSET);
    check_state(LP_IMAGE_VALID, &img_a); /* nothing was erased */
    m = begin_msg(img_a.header, 36);
    request(&m, 0);
    static const uint32_t bad[] = {1, 0x100, 0x3FFF, 0x4001, SLOT_BYTES, SLOT_BYTES + 0x4000u, 0xFFFFFFFFu,
                                   0x10000u};
    for (size_t i = 0; i < COUNT(bad); i++) {
        m = erase_msg(bad[i]);
        uint16_t s = send_msg(&m);
        poll_all();
        expect_nak(s, LP_TYPE_FLASH_ERASE, LP_ERR_BAD_OFFSET);
    }
    /* Every sector start is accepted and leaves the sector erased, its neighbours not. */
    CHECK(lp_port_flash_write(slot_at() + 0x7FFF, (const uint8_t[]){0}, 1) == 0);
    CHECK(lp_port_flash_write(slot_at() + 0x8000, (const uint8_t[]){0}, 1) == 0);
    m = erase_msg(0x4000);
    request(&m, 0);
    CHECK(flash_erased(slot_at() + 0x4000, 0x4000));
    uint8_t b;
    CHECK(lp_port_flash_read(slot_at() + 0x8000, &b, 1) == 0 && b == 0);
    for (uint32_t i = 0; i < 10; i++) {
        uint32_t off, size;
        CHECK(lp_image_slot_sector(i, &off, &size));
        m = erase_msg(off);
        request(&m, 0);
        CHECK(flash_erased(slot_at() + off, size));
    }
    static const uint8_t three[3] = {0};
    uint16_t s = send_packet(LP_TYPE_FLASH_ERASE, three, 3);
    poll_all();
    expect_nak(s, LP_TYPE_FLASH_ERASE, LP_ERR_BAD_LENGTH);
}

static void naks_write(void)
{
    lp_host_flash_clear();
    make_image(&img_a, 20000, 0x000100, 7);
    start_bootloader();
    static uint8_t data[CHUNK + 1];
    for (size_t i = 0; i < sizeof data; i++) {
        data[i] = (uint8_t)(i * 13u + 5u);
    }
    /* Without UPDATE_BEGIN: NO_UPDATE, but a bad data_crc is found first; NO_UPDATE before BAD_OFFSET. */
    lp_msg m = write_msg(0, data, 100);
    request(&m, LP_ERR_NO_UPDATE);
    m.flash_write.data_crc ^= 1;
    request(&m, LP_ERR_CHUNK_CRC);
    m = write_msg(1u << 30, data, 100);
    request(&m, LP_ERR_NO_UPDATE);
    CHECK(flash_erased(slot_at(), 0x4000));
    m = begin_msg(img_a.header, 36);
    request(&m, 0);
    /* data_crc: of the data, not of anything else. */
    m = write_msg(0, data, 100);
    m.flash_write.data_crc = lp_crc32_update(0, data, 99);
    request(&m, LP_ERR_CHUNK_CRC);
    CHECK(flash_erased(slot_at(), 0x4000)); /* nothing programmed */
    /* Past payload_size (20000): the end, the boundary, an offset that would wrap. */
    m = write_msg(20000 - 99, data, 100);
    request(&m, LP_ERR_BAD_OFFSET);
    m = write_msg(20000, data, 1);
    request(&m, LP_ERR_BAD_OFFSET);
    m = write_msg(0xFFFFFFFFu, data, 2);
    request(&m, LP_ERR_BAD_OFFSET);
    m = write_msg(20000 - 100, data, 100);
    request(&m, 0);
    /* An empty chunk is a wrong length (1 <= N). */
    m = write_msg(0, data, 0);
    request(&m, LP_ERR_BAD_LENGTH);
    static const uint8_t seven[7] = {0};
    uint16_t s = send_packet(LP_TYPE_FLASH_WRITE, seven, 7);
    poll_all();
    expect_nak(s, LP_TYPE_FLASH_WRITE, LP_ERR_BAD_LENGTH);
    /* The largest chunk; one byte more does not fit the packet (OVERSIZE from the decoder). */
    m = write_msg(0, data, CHUNK);
    request(&m, 0);
    uint8_t back[CHUNK];
    CHECK(lp_port_flash_read(slot_at(), back, CHUNK) == 0 && memcmp(back, data, CHUNK) == 0);
    m = write_msg(0, data, CHUNK + 1);
    send_msg(&m);
    poll_all();
    expect_nak(0, 0, LP_ERR_OVERSIZE);
    /* The same chunk twice is harmless; different data over it needs an erase: FLASH_ERROR. */
    m = write_msg(0, data, CHUNK);
    request(&m, 0);
    m = write_msg(1, data, 200);
    request(&m, LP_ERR_FLASH_ERROR);
    /* After the erase it is accepted. */
    m = erase_msg(0);
    request(&m, 0);
    m = write_msg(1, data, 200);
    request(&m, 0);
    CHECK(lp_port_flash_read(slot_at() + 1, back, 200) == 0 && memcmp(back, data, 200) == 0);
    check_state(LP_IMAGE_NONE, NULL);
}

static void naks_verify_boot(void)
{
    lp_host_flash_clear();
    start_bootloader();
    request_empty(LP_TYPE_UPDATE_VERIFY, LP_ERR_NO_UPDATE);
    request_empty(LP_TYPE_BOOT, LP_ERR_NO_IMAGE);
    CHECK(!lp_host_take_start_request());
    /* A complete image except one chunk: VERIFY_FAILED, and the record sector stays erased. */
    make_image(&img_a, 9000, 0x000500, 8);
    lp_msg m = begin_msg(img_a.header, 36);
    request(&m, 0);
    write_range(0, img_a.payload, 8000, 0);
    request_empty(LP_TYPE_UPDATE_VERIFY, LP_ERR_VERIFY_FAILED);
    CHECK(flash_erased(record_at(), 16384));
    check_state(LP_IMAGE_NONE, NULL);
    request_empty(LP_TYPE_BOOT, LP_ERR_NO_IMAGE);
    /* The rest written: verified, record in place; twice is harmless. */
    write_range(8000, img_a.payload + 8000, 1000, 0);
    request_empty(LP_TYPE_UPDATE_VERIFY, 0);
    uint8_t rec[36];
    CHECK(lp_port_flash_read(record_at(), rec, 36) == 0 && memcmp(rec, img_a.header, 36) == 0);
    CHECK(flash_erased(record_at() + 36, 16384 - 36));
    request_empty(LP_TYPE_UPDATE_VERIFY, 0);
    check_state(LP_IMAGE_VALID, &img_a);
    /* A record that does not read back (the record sector not erased where it goes): FLASH_ERROR. */
    make_image(&img_b, 9000, 0x000600, 9);
    m = begin_msg(img_b.header, 36);
    request(&m, 0);
    m = erase_msg(0);
    request(&m, 0);
    write_range(0, img_b.payload, 9000, 0);
    CHECK(lp_port_flash_write(record_at() + 12, (const uint8_t[]){0x00}, 1) == 0); /* layout_id 0xAC */
    request_empty(LP_TYPE_UPDATE_VERIFY, LP_ERR_FLASH_ERROR);
    check_state(LP_IMAGE_NONE, NULL);
    request_empty(LP_TYPE_BOOT, LP_ERR_NO_IMAGE);
    /* An image whose payload was changed after VERIFY: NO_IMAGE. */
    m = begin_msg(img_b.header, 36);
    request(&m, 0);
    request_empty(LP_TYPE_UPDATE_VERIFY, 0);
    check_state(LP_IMAGE_VALID, &img_b);
    clear_a_bit(slot_at() + 4500);
    check_state(LP_IMAGE_INVALID, &img_b);
    request_empty(LP_TYPE_BOOT, LP_ERR_NO_IMAGE);
    CHECK(!lp_host_take_start_request());
    /* A byte more on an empty message is ignored (SPEC Conventions): the same answers. */
    static const uint8_t one[1] = {0};
    uint16_t s = send_packet(LP_TYPE_BOOT, one, 1);
    poll_all();
    expect_nak(s, LP_TYPE_BOOT, LP_ERR_NO_IMAGE);
    CHECK(!lp_host_take_start_request());
}

static void naks_other(void)
{
    lp_host_flash_clear();
    start_bootloader();
    uint8_t pay[64] = {0};
    /* Display messages: WRONG_MODE, whatever their length. */
    static const struct { uint8_t type; uint8_t len; } display[] = {
        {LP_TYPE_FRAME_DATA, 10}, {LP_TYPE_FRAME_DATA, 3}, {LP_TYPE_PRESENT, 10}, {LP_TYPE_PRESENT, 0},
        {LP_TYPE_SET_BRIGHTNESS, 1}, {LP_TYPE_SET_LUT, 4}, {LP_TYPE_SET_POWER_LIMIT, 4},
        {LP_TYPE_SET_BLANK_TIMEOUT, 4}, {LP_TYPE_SET_SCAN, 6}, {LP_TYPE_TEST_PATTERN, 10},
        {LP_TYPE_TEST_PATTERN, 11},
    };
    for (size_t i = 0; i < COUNT(display); i++) {
        uint16_t s = send_packet(display[i].type, pay, display[i].len);
        poll_all();
        expect_nak(s, display[i].type, LP_ERR_WRONG_MODE);
    }
    /* Unknown types, reserved ranges and device types included. */
    static const uint8_t unknown[] = {0x00, 0x04, 0x12, 0x26, 0x2F, 0x38, 0x3F, 0x7F, 0x81, 0x90,
                                      0x91, 0xB0, 0xB1, 0xB2, 0xFF};
    for (size_t i = 0; i < COUNT(unknown); i++) {
        uint16_t s = send_packet(unknown[i], pay, 4);
        poll_all();
        expect_nak(s, unknown[i], LP_ERR_UNKNOWN_TYPE);
    }
    /* Wrong lengths of the bootloader's own messages. */
    static const struct { uint8_t type; uint8_t len; } bad_len[] = {
        {LP_TYPE_HELLO, 0}, {LP_TYPE_ENTER_BOOTLOADER, 3}, {LP_TYPE_GET_SLOT, 1}, {LP_TYPE_FLASH_ERASE, 3},
        {LP_TYPE_FLASH_WRITE, 7}, {LP_TYPE_UPDATE_BEGIN, 20}, {LP_TYPE_UPDATE_BEGIN, 37},
    };
    for (size_t i = 0; i < COUNT(bad_len); i++) {
        uint16_t s = send_packet(bad_len[i].type, pay, bad_len[i].len);
        poll_all();
        expect_nak(s, bad_len[i].type, LP_ERR_BAD_LENGTH);
    }
    CHECK(lp_host_reset_count() == 0 && !lp_host_take_start_request());
    /* ENTER_BOOTLOADER: ACK with the key (already here), BAD_VALUE without. */
    lp_msg m = {.type = LP_TYPE_ENTER_BOOTLOADER};
    m.enter_bootloader.key = LP_UPDATE_ENTER_BOOTLOADER_KEY;
    request(&m, 0);
    m.enter_bootloader.key = 0x424F4F54u; /* the bytes in the other order */
    request(&m, LP_ERR_BAD_VALUE);
    CHECK(lp_host_reset_count() == 0 && !lp_port_take_boot_request());
    /* PING -> PONG, up to max_payload; HELLO version 0 -> BAD_VERSION. */
    static uint8_t data[LP_BOOT_MAX_PAYLOAD];
    for (size_t i = 0; i < sizeof data; i++) {
        data[i] = (uint8_t)i;
    }
    lp_msg p = {.type = LP_TYPE_PING};
    p.ping.data = data;
    p.ping.data_len = sizeof data;
    send_msg(&p);
    poll_all();
    lp_msg r;
    CHECK(next_reply(&r, NULL) && r.type == LP_TYPE_PONG && r.pong.data_len == sizeof data &&
          memcmp(r.pong.data, data, sizeof data) == 0);
    lp_msg h = {.type = LP_TYPE_HELLO};
    h.hello.host_version = 0;
    request(&h, LP_ERR_BAD_VERSION);
    lp_msg_stats st = get_stats();
    CHECK(st.naks_sent == COUNT(display) + COUNT(unknown) + COUNT(bad_len) + 2 && st.crc_errors == 0 &&
          st.framing_errors == 0);
}

/* A packet as bytes COBS-encoded with a wrong CRC. */
static void send_bad_crc(void)
{
    uint8_t pk[16] = {LP_TYPE_HELLO, 1, 0, 1};
    uint32_t crc = lp_crc32_update(0, pk, 4) ^ 0x100u;
    put32(pk + 4, crc);
    size_t len = lp_cobs_encode(pk, 8, wire, sizeof wire - 1);
    wire[len] = 0;
    send_raw(wire, len + 1);
}

static void packet_errors(void)
{
    lp_host_flash_clear();
    start_bootloader();
    send_bad_crc();
    static const uint8_t framing[] = {0x05, 0x01, 0x00}; /* a block running past the delimiter */
    send_raw(framing, sizeof framing);
    static const uint8_t short_pk[] = {0x04, 0x01, 0x02, 0x03, 0x00};
    send_raw(short_pk, sizeof short_pk);
    static uint8_t big[LP_WIRE_MAX(LP_BOOT_MAX_PAYLOAD) + 10];
    memset(big, 0x11, sizeof big - 1);
    big[sizeof big - 1] = 0;
    send_raw(big, sizeof big);
    static const uint8_t empties[] = {0, 0, 0};
    send_raw(empties, sizeof empties);
    poll_all();
    expect_nak(0, 0, LP_ERR_BAD_CRC);
    expect_nak(0, 0, LP_ERR_FRAMING);
    expect_nak(0, 0, LP_ERR_SHORT);
    expect_nak(0, 0, LP_ERR_OVERSIZE);
    CHECK(no_reply());
    lp_msg_stats st = get_stats();
    CHECK(st.crc_errors == 1 && st.framing_errors == 3 && st.naks_sent == 4);
    /* The bootloader still answers after all that. */
    CHECK(hello().flags == 3);
}

static unsigned resets_seen;
static size_t pending_at_reset;
static void count_reset(void)
{
    resets_seen++;
    pending_at_reset = lp_host_pipe_pending();
}

static void handover(void)
{
    lp_host_flash_clear();
    make_image(&img_a, 4000, 0x000700, 10);
    install_direct(&img_a);
    /* The reset decision: a pending request keeps the bootloader, once. */
    (void)lp_port_take_boot_request();
    CHECK(lp_boot_should_start_application());
    lp_port_reset_to_bootloader();
    CHECK(!lp_boot_should_start_application());
    CHECK(lp_boot_should_start_application());
    lp_host_flash_clear();
    CHECK(!lp_boot_should_start_application());
    lp_port_reset_to_bootloader();
    CHECK(!lp_boot_should_start_application() && !lp_port_take_boot_request()); /* consumed, also with no image */
    /* BOOT: ACK out first, then the start request; what follows BOOT in the same poll is not
     * served by the bootloader (the application would get it on a board). */
    install_direct(&img_a);
    start_bootloader();
    lp_host_on_reset(count_reset);
    uint16_t s = send_empty(LP_TYPE_BOOT);
    send_empty(LP_TYPE_GET_STATS);
    lp_boot_poll();
    CHECK(lp_host_take_start_request());
    expect_ack(s, LP_TYPE_BOOT);
    CHECK(no_reply());
    CHECK(!lp_host_take_start_request() && resets_seen == 0);
    /* RESET: ACK, then lp_port_reset with the ACK already written. */
    start_bootloader();
    lp_host_on_reset(count_reset);
    unsigned before = lp_host_reset_count();
    s = send_empty(LP_TYPE_RESET);
    poll_all();
    CHECK(lp_host_reset_count() == before + 1 && resets_seen == 1 && pending_at_reset > 0);
    expect_ack(s, LP_TYPE_RESET);
    CHECK(!lp_host_take_start_request());
    lp_host_on_reset(NULL);
    /* The watchdog is kicked by every poll. */
    unsigned k = lp_host_watchdog_kicks();
    lp_boot_poll();
    lp_boot_poll();
    CHECK(lp_host_watchdog_kicks() == k + 2);
}

static void never_boots_bad(void)
{
    lp_host_flash_clear();
    start_bootloader();
    make_image(&img_a, 140000, 0x000800, 11);
    update(&img_a);
    CHECK(lp_boot_should_start_application());
    /* One payload bit anywhere: the image never runs. */
    for (int trial = 0; trial < 20; trial++) {
        lp_host_flash_clear();
        start_bootloader();
        update(&img_a);
        uint32_t at = trial == 0 ? 0 : trial == 1 ? img_a.size - 1 : rnd() % img_a.size;
        clear_a_bit(slot_at() + at);
        CHECKF(!lp_boot_should_start_application(), "byte %u", at);
        request_empty(LP_TYPE_BOOT, LP_ERR_NO_IMAGE);
        CHECK(!lp_host_take_start_request());
    }
}

/* After every single packet of an update from image A to image B, the slot is bootable only
 * with A complete (until UPDATE_BEGIN) or B complete (from UPDATE_VERIFY on), and not at all
 * in between: wherever the power is cut, the board comes back to A, B or the bootloader. */
static void power_cut(void)
{
    lp_host_flash_clear();
    make_image(&img_a, 180000, 0x000901, 12);
    make_image(&img_b, 230000, 0x000902, 13);
    install_direct(&img_a);
    start_bootloader();
    enum { OLD, BETWEEN, NEW } phase = OLD;
    unsigned packets = 0, between = 0;
    lp_msg m;
    /* One packet, one poll, one reply, then the check. */
#define STEP(msg_ptr, want_error)                                                                  \
    do {                                                                                          \
        request((msg_ptr), (want_error));                                                         \
        packets++;                                                                                \
        lp_image_header rec;                                                                      \
        lp_image_state st = lp_image_slot_state(&rec);                                            \
        if (phase == OLD) {                                                                       \
            CHECKF(st == LP_IMAGE_VALID && rec.payload_crc == img_a.f.payload_crc, "packet %u", packets); \
        } else if (phase == BETWEEN) {                                                            \
            CHECKF(st == LP_IMAGE_NONE, "packet %u: state %d", packets, (int)st);                 \
            between++;                                                                            \
        } else {                                                                                  \
            CHECKF(st == LP_IMAGE_VALID && rec.payload_crc == img_b.f.payload_crc, "packet %u", packets); \
        }                                                                                         \
        CHECK(lp_boot_should_start_application() == (st == LP_IMAGE_VALID));                     \
    } while (0)
    m = (lp_msg){.type = LP_TYPE_HELLO};
    m.hello.host_version = 1;
    send_msg(&m);
    poll_all();
    lp_msg r;
    CHECK(next_reply(&r, NULL) && r.type == LP_TYPE_INFO && r.info.layout_id == LAYOUT_ID);
    m = (lp_msg){.type = LP_TYPE_GET_SLOT};
    send_msg(&m);
    poll_all();
    CHECK(next_reply(&r, NULL) && r.type == LP_TYPE_SLOT && r.slot.image_state == 1);
    /* A refused header changes nothing either. */
    header_fields bad = img_b.f;
    bad.board_id = 2;
    uint8_t h[36];
    write_header(h, &bad);
    m = begin_msg(h, 36);
    STEP(&m, LP_ERR_WRONG_BOARD);
    m = begin_msg(img_b.header, 36);
    phase = BETWEEN;
    STEP(&m, 0);
    for (uint32_t i = 0; i < 10; i++) {
        uint32_t off, size;
        CHECK(lp_image_slot_sector(i, &off, &size));
        if (off >= img_b.size) {
            break;
        }
        m = erase_msg(off);
        STEP(&m, 0);
        uint32_t end = off + size < img_b.size ? off + size : img_b.size;
        for (uint32_t at = off; at < end; at += CHUNK) {
            uint32_t len = end - at < CHUNK ? end - at : CHUNK;
            m = write_msg(at, img_b.payload + at, len);
            STEP(&m, 0);
        }
    }
    /* Right before UPDATE_VERIFY the whole of B is in the slot, and still nothing boots. */
    uint32_t crc;
    CHECK(lp_image_slot_crc(0, img_b.size, &crc) == 0 && crc == img_b.f.payload_crc);
    m = (lp_msg){.type = LP_TYPE_UPDATE_VERIFY};
    phase = NEW;
    STEP(&m, 0);
    m = (lp_msg){.type = LP_TYPE_UPDATE_VERIFY};
    STEP(&m, 0);
#undef STEP
    CHECK(between > 200);
    /* A power cut (a new bootloader start, session gone) right after UPDATE_BEGIN: NONE, and
     * writes need a new UPDATE_BEGIN. */
    m = begin_msg(img_a.header, 36);
    request(&m, 0);
    start_bootloader();
    check_state(LP_IMAGE_NONE, NULL);
    m = write_msg(0, img_a.payload, 10);
    request(&m, LP_ERR_NO_UPDATE);
    request_empty(LP_TYPE_UPDATE_VERIFY, LP_ERR_NO_UPDATE);
}

/* ---- the application's side ---- */

static void app_enter_bootloader(void)
{
    lp_host_flash_clear();
    start_application(1);
    lp_host_on_reset(count_reset);
    resets_seen = 0;
    lp_msg m = {.type = LP_TYPE_ENTER_BOOTLOADER};
    m.enter_bootloader.key = LP_UPDATE_ENTER_BOOTLOADER_KEY ^ 1u;
    request(&m, LP_ERR_BAD_VALUE);
    CHECK(resets_seen == 0 && !lp_port_take_boot_request());
    static const uint8_t three[3] = {0x42, 0x4F, 0x4F};
    uint16_t s = send_packet(LP_TYPE_ENTER_BOOTLOADER, three, 3);
    poll_all();
    expect_nak(s, LP_TYPE_ENTER_BOOTLOADER, LP_ERR_BAD_LENGTH);
    /* With a bootloader: ACK, written before the reset, and the request for the bootloader left. */
    m.enter_bootloader.key = LP_UPDATE_ENTER_BOOTLOADER_KEY;
    s = send_msg(&m);
    poll_all();
    CHECK(resets_seen == 1 && pending_at_reset > 0);
    expect_ack(s, LP_TYPE_ENTER_BOOTLOADER);
    CHECK(lp_port_take_boot_request() && !lp_port_take_boot_request());
    /* The bootloader then stays, even with a valid image. */
    make_image(&img_a, 2000, 0x000A00, 14);
    install_direct(&img_a);
    request(&m, 0);
    CHECK(!lp_boot_should_start_application() && lp_boot_should_start_application());
    /* Without a bootloader: WRONG_MODE, no reset, no request. */
    start_application(0);
    lp_host_on_reset(count_reset);
    resets_seen = 0;
    request(&m, LP_ERR_WRONG_MODE);
    m.enter_bootloader.key = 0;
    request(&m, LP_ERR_BAD_VALUE); /* the key is checked first */
    CHECK(resets_seen == 0 && !lp_port_take_boot_request());
    lp_host_on_reset(NULL);
}

static void app_update_messages(void)
{
    lp_host_flash_clear();
    start_application(1);
    lp_host_on_reset(count_reset);
    resets_seen = 0;
    request_empty(LP_TYPE_BOOT, 0);
    CHECK(resets_seen == 0 && !lp_host_take_start_request());
    uint16_t s = send_empty(LP_TYPE_RESET);
    poll_all();
    CHECK(resets_seen == 1 && pending_at_reset > 0 && !lp_port_take_boot_request());
    expect_ack(s, LP_TYPE_RESET);
    /* The bootloader's messages: WRONG_MODE, also with a length that would be wrong. */
    uint8_t pay[40] = {0};
    static const struct { uint8_t type; uint8_t len; } boot_only[] = {
        {LP_TYPE_GET_SLOT, 2}, {LP_TYPE_GET_SLOT, 0}, {LP_TYPE_UPDATE_BEGIN, 36}, {LP_TYPE_FLASH_ERASE, 4},
        {LP_TYPE_FLASH_WRITE, 20}, {LP_TYPE_FLASH_WRITE, 3}, {LP_TYPE_UPDATE_VERIFY, 0}, {LP_TYPE_UPDATE_VERIFY, 1},
    };
    lp_host_flash_clear();
    for (size_t i = 0; i < COUNT(boot_only); i++) {
        s = send_packet(boot_only[i].type, pay, boot_only[i].len);
        poll_all();
        expect_nak(s, boot_only[i].type, LP_ERR_WRONG_MODE);
    }
    CHECK(flash_erased(0, LP_HOST_FLASH_SIZE)); /* nothing touched the flash */
    /* A byte more on an empty message is ignored (SPEC Conventions): BOOT is still "nothing to do". */
    static const uint8_t one[1] = {0};
    s = send_packet(LP_TYPE_BOOT, one, 1);
    poll_all();
    expect_ack(s, LP_TYPE_BOOT);
    CHECK(resets_seen == 1);
    /* SLOT is a device type: unknown to the application. */
    s = send_packet(LP_TYPE_SLOT, pay, 19);
    poll_all();
    expect_nak(s, LP_TYPE_SLOT, LP_ERR_UNKNOWN_TYPE);
    lp_host_on_reset(NULL);
}

static void app_info(void)
{
    /* No record: the built-in version; bit 0 follows the port. */
    lp_host_flash_clear();
    start_application(0);
    lp_msg_info info = hello();
    CHECK(info.flags == 0 && info.firmware_version == LP_FIRMWARE_VERSION && info.board_id == 1);
    start_application(1);
    info = hello();
    CHECK(info.flags == 1 && info.firmware_version == LP_FIRMWARE_VERSION);
    CHECK(info.frame_buffers == LP_FRAME_BUFFERS && info.layout_id == LP_LAYOUT_ID); /* the application's own */
    /* A valid record: its version and layout id (an image built for another layout here), read
     * once at init. */
    const uint32_t other_layout = LP_LAYOUT_ID ^ 0x5A5A5A5Au;
    make_image(&img_a, 70000, 0x0A0B0C, 15);
    img_a.f.layout_id = other_layout;
    write_header(img_a.header, &img_a.f);
    CHECK(img_a.f.firmware_version != LP_FIRMWARE_VERSION);
    install_direct(&img_a);
    info = hello();
    CHECK(info.firmware_version == LP_FIRMWARE_VERSION && info.layout_id == LP_LAYOUT_ID); /* not re-read */
    start_application(1);
    info = hello();
    CHECK(info.firmware_version == 0x0A0B0C && info.layout_id == other_layout && info.flags == 1);
    clear_a_bit(slot_at() + 123);
    info = hello();
    CHECK(info.firmware_version == 0x0A0B0C && info.layout_id == other_layout); /* what it was booted from */
    /* An invalid record at init: the built-in version and layout id. */
    start_application(1);
    info = hello();
    CHECK(info.firmware_version == LP_FIRMWARE_VERSION && info.layout_id == LP_LAYOUT_ID);
    lp_host_set_has_bootloader(-1);
}

int main(int argc, char **argv)
{
    static const lp_suite suites[] = {
        {"image_header", image_header},
        {"image_state", image_state},
        {"slot_geometry", slot_geometry},
        {"update_sequence", update_sequence},
        {"get_slot", get_slot_suite},
        {"naks_begin", naks_begin},
        {"naks_erase", naks_erase},
        {"naks_write", naks_write},
        {"naks_verify_boot", naks_verify_boot},
        {"naks_other", naks_other},
        {"packet_errors", packet_errors},
        {"handover", handover},
        {"never_boots_bad", never_boots_bad},
        {"power_cut", power_cut},
        {"app_enter_bootloader", app_enter_bootloader},
        {"app_update_messages", app_update_messages},
        {"app_info", app_info},
    };
    return lp_test_main(argc, argv, suites, COUNT(suites));
}
