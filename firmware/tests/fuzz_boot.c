/* libFuzzer target for the bootloader's request handling (src/boot: lp_boot_poll and the
 * lp_boot_slot_* steps behind it) on the host port: in-memory link pipe, flash in RAM.
 *
 * The input is a script, not wire bytes, so that the fuzzer gets past the packet CRC, the header
 * CRC and FLASH_WRITE's data_crc and reaches erase, write, verify and boot:
 *   byte 0   setup: bits 0-1 the flash at power-on (0 erased, 1 the harness's valid image
 *            installed, 2 that image with one payload bit cleared: INVALID, 3 the image with a
 *            record that fails its header CRC: NONE); bit 2 the clock starts just below its
 *            wrap; bits 3-7 the high bits of the first host seq (seq wrap).
 *   then records, each a selector byte s and its arguments (missing input bytes read as 0):
 *   s >> 5 = 0, 1  a packet of type T (below), length L, L payload bytes; the harness fixes a
 *                  FLASH_WRITE's data_crc and, when L >= 36, an UPDATE_BEGIN's header CRC
 *            2, 3  the same, sent exactly as given
 *                  T: s & 0x1F < 16: that type (0x00-0x0F); < 24: 0x30 + (s & 0x1F) - 16; else the
 *                  next byte. L: one byte; 0xF8-0xFF: a u16 LE follows, mod max_payload + 9
 *            4     UPDATE_BEGIN with the harness image's header, patched: mask byte m, then per
 *                  set bit (in order) 0 board_id u16, 1 load_address u32, 2 payload_size u16,
 *                  3 payload_size u32 (2 and 3: the slot's size + a signed byte), 4 layout_id
 *                  u32 + firmware_version u32, 5 one byte k, then by k & 3 magic u32 /
 *                  format_version u16 / header_size u16 / flags u16, 6 payload_crc u32 (else: the
 *                  CRC of the image padded with 0xFF to payload_size), 7 one byte x: header CRC
 *                  byte x & 3 ^= x | 1 (the header CRC is recomputed before 7)
 *            5     FLASH_WRITE of the image (padded with 0xFF) at slot offset u16 LE, length
 *                  u16 LE mod CHUNK + 2; s & 1: data_crc off by one; s & 2: the offset's low
 *                  byte is a signed distance instead, of the write's end from the payload's end
 *                  (the session's payload_size, else the image's); s & 4: chunks of that length
 *                  (0: CHUNK) from the offset to the payload's end, W at a time (at most 32)
 *            6     FLASH_ERASE of slot sector (s & 0x1F) mod the sector count
 *            7     by (s >> 3) & 3: 0 raw: length byte, bytes; 1 the next packet record's wire
 *                  bytes corrupted: position u16, xor byte; xor 0: instead the bootloader's next
 *                  flash erase or write fails (the port refuses it; a write after programming
 *                  its first <position> bytes); 2 burst: the next (s & 7) + 2 records are sent
 *                  together before the bootloader is polled (the host's write window); 3 the
 *                  clock advances by a u32 mod 2^28, then one poll (in a burst: no poll).
 * After each record (or burst) the bootloader is polled until it has read everything.
 *
 * Oracle: the harness keeps its own model of the bootloader (SPEC.md section 8 and 1-2: the
 * session, the flash, the counters) and every reply must be exactly the one the model expects;
 * a mirror decoder over the bytes sent tells which request each reply answers. abort()s on:
 *   - a start request (lp_host_take_start_request) when the slot is not VALID, by the harness's
 *     own check and by lp_image_slot_state; a start or reset without the ACK that announces it;
 *   - device bytes that do not decode (lp_decoder, lp_msg_decode) into device packets (0x80+)
 *     with consecutive seq, or a reply that differs from the model's, or one without a request,
 *     or a request without a reply, or bytes after a BOOT/RESET ACK;
 *   - the record sector changing other than to erased (UPDATE_BEGIN), to the session's header
 *     with the slot VALID (UPDATE_VERIFY), or to a header cut short that does not parse (an
 *     UPDATE_VERIFY whose write the port refused);
 *   - any flash access outside the flash, any erase or write the request being handled does not
 *     call for (checked at the call: lp_port_flash_* are wrapped with ld --wrap), and a refused
 *     erase or write not answered with FLASH_ERROR;
 *   - through the sanitizers, any out-of-bounds access or UB, and the bootloader's asserts.
 *
 * Built with -DLP_FUZZ_BOOT_SEEDS instead, this file is the seed writer (main: a directory). */
#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "lp_boot.h"
#include "lp_protocol.h"

#define CHUNK (LP_BOOT_MAX_PAYLOAD - LP_UPDATE_FLASH_WRITE_OVERHEAD)
/* The harness image: crosses the slot's first sector boundary (16 KB), so an update needs two
 * erases and a write that spans both sectors. */
#define IMG_SIZE 17000u
#define MAX_RECORDS 256u

/* Selectors (the seed writer builds inputs from these). */
#define SEL_TYPED(idx) ((uint8_t)(idx))           /* checksums fixed by the harness */
#define SEL_TYPED_AS_IS(idx) ((uint8_t)(0x40u | (idx)))
#define IDX_ANY_TYPE 24u                          /* the type byte follows */
#define SEL_BEGIN 0x80u
#define SEL_WRITE 0xA0u
#define SEL_WRITE_BAD_CRC 0xA1u
#define SEL_WRITE_AT_END 0xA2u
#define SEL_WRITE_ALL 0xA4u
#define SEL_ERASE(sector) ((uint8_t)(0xC0u | (sector)))
#define SEL_RAW 0xE0u
#define SEL_CORRUPT 0xE8u
#define SEL_BURST(n) ((uint8_t)(0xF0u | ((n) - 2u)))
#define SEL_CLOCK 0xF8u

#ifdef LP_FUZZ_BOOT_SEEDS

#include "fuzz_seed.h"

/* Type index for SEL_TYPED: 0x00-0x0F as they are, update requests from 16. */
static unsigned type_index(uint8_t type) { return type < 0x10u ? type : 16u + (type - 0x30u); }


static void typed(seed *s, uint8_t type, const uint8_t *payload, uint8_t len)
{
    s8(s, SEL_TYPED(type_index(type)));
    s8(s, len);
    for (uint8_t i = 0; i < len; i++) {
        s8(s, payload[i]);
    }
}
static void empty(seed *s, uint8_t type) { typed(s, type, NULL, 0); }
/* A type outside the selector's table, with an empty payload. */
static void any_type(seed *s, uint8_t type)
{
    s8(s, SEL_TYPED(IDX_ANY_TYPE));
    s8(s, type);
    s8(s, 0);
}
static void hello(seed *s) { typed(s, LP_TYPE_HELLO, (const uint8_t[]){1}, 1); }
static void get_slot(seed *s, uint16_t first)
{
    typed(s, LP_TYPE_GET_SLOT, (const uint8_t[]){(uint8_t)first, (uint8_t)(first >> 8)}, 2);
}
/* UPDATE_BEGIN with the harness header; the caller appends the patched fields' values. */
static void begin_patched(seed *s, uint8_t mask)
{
    s8(s, SEL_BEGIN);
    s8(s, mask);
}
static void begin(seed *s) { begin_patched(s, 0); }
static void image_write(seed *s, uint32_t off, uint32_t n)
{
    s8(s, SEL_WRITE);
    s16(s, off);
    s16(s, n);
}
/* The whole image in chunks; window > 1: bursts of that many writes, as the host sends them. */
static void write_image(seed *s, unsigned window)
{
    for (uint32_t off = 0; off < IMG_SIZE;) {
        if (window > 1) {
            s8(s, SEL_BURST(window));
        }
        for (unsigned k = 0; k < (window > 1 ? window : 1u); k++) {
            uint32_t n = IMG_SIZE - off < CHUNK ? IMG_SIZE - off : CHUNK;
            if (n == 0) {
                s8(s, SEL_CLOCK); /* fills the burst */
                s32(s, 1000);
                continue;
            }
            image_write(s, off, n);
            off += n;
        }
    }
}


int main(int argc, char **argv)
{
    const char *dir = seed_dir(argc, argv);
    seed s;

    /* The update sequence of SPEC section 8 on an erased board. */
    s.n = 0;
    s8(&s, 0);
    hello(&s);
    get_slot(&s, 0);
    begin(&s);
    write_image(&s, 1);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    empty(&s, LP_TYPE_BOOT);
    hello(&s);
    save(dir, "update-erased", &s);

    /* Over an installed image: the sectors are erased first; then RESET. */
    s.n = 0;
    s8(&s, 1);
    get_slot(&s, 0);
    begin(&s);
    s8(&s, SEL_ERASE(0));
    s8(&s, SEL_ERASE(1));
    write_image(&s, 1);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    empty(&s, LP_TYPE_BOOT);
    empty(&s, LP_TYPE_RESET);
    save(dir, "update-over-valid", &s);

    /* W = 3 writes in flight, then STATS. */
    s.n = 0;
    s8(&s, 0);
    begin(&s);
    write_image(&s, 3);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    empty(&s, LP_TYPE_GET_STATS);
    empty(&s, LP_TYPE_BOOT);
    save(dir, "update-burst", &s);

    /* A header claiming a larger payload: its CRC covers the erased tail. */
    s.n = 0;
    s8(&s, 0);
    begin_patched(&s, 0x04);
    s16(&s, 20000);
    write_image(&s, 1);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    empty(&s, LP_TYPE_BOOT);
    save(dir, "update-resized", &s);

    /* A record that is not a header: UPDATE_BEGIN must erase it for UPDATE_VERIFY to write. */
    s.n = 0;
    s8(&s, 3);
    hello(&s);
    begin(&s);
    s8(&s, SEL_ERASE(0));
    s8(&s, SEL_ERASE(1));
    write_image(&s, 1);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    empty(&s, LP_TYPE_BOOT);
    save(dir, "update-garbage-record", &s);

    /* The bounds: a payload of the whole slot (its CRC covers the erased rest) and one byte more,
     * writes ending at the payload's end and one past it, the last sector, the last SLOT page. */
    s.n = 0;
    s8(&s, 0);
    begin_patched(&s, 0x0C);
    s8(&s, 1); /* TOO_LARGE */
    begin_patched(&s, 0x0C);
    s8(&s, 0);
    write_image(&s, 1);
    s8(&s, SEL_WRITE_AT_END);
    s16(&s, 0);
    s16(&s, CHUNK);
    s8(&s, SEL_WRITE_AT_END);
    s16(&s, 1);
    s16(&s, 1);
    s8(&s, SEL_ERASE(9));
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    get_slot(&s, 9);
    empty(&s, LP_TYPE_BOOT);
    save(dir, "bounds", &s);

    /* The same in four records: the whole image in one. */
    s.n = 0;
    s8(&s, 0);
    begin(&s);
    s8(&s, SEL_WRITE_ALL);
    s16(&s, 0);
    s16(&s, 0);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    empty(&s, LP_TYPE_BOOT);
    save(dir, "update-short", &s);

    /* UPDATE_VERIFY's record write refused after 20 bytes: not bootable; a second UPDATE_VERIFY
     * completes the record (its rest is still erased), and so does a new UPDATE_BEGIN. */
    s.n = 0;
    s8(&s, 0);
    begin(&s);
    s8(&s, SEL_WRITE_ALL);
    s16(&s, 0);
    s16(&s, 0);
    s8(&s, SEL_CORRUPT);
    s16(&s, 20);
    s8(&s, 0);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    empty(&s, LP_TYPE_BOOT);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    begin(&s);
    empty(&s, LP_TYPE_UPDATE_VERIFY);
    empty(&s, LP_TYPE_BOOT);
    save(dir, "verify-refused", &s);

    /* A valid image boots at once. */
    s.n = 0;
    s8(&s, 1);
    hello(&s);
    empty(&s, LP_TYPE_BOOT);
    get_slot(&s, 0);
    save(dir, "boot-valid", &s);

    /* The refusals, on an INVALID slot; the clock near its wrap, seq near 0xFFFF. */
    s.n = 0;
    s8(&s, 2 | 4 | 0xF8);
    empty(&s, LP_TYPE_BOOT);          /* NO_IMAGE */
    empty(&s, LP_TYPE_UPDATE_VERIFY); /* NO_UPDATE */
    image_write(&s, 0, 16);           /* NO_UPDATE */
    typed(&s, LP_TYPE_FLASH_ERASE, (const uint8_t[]){1, 0, 0, 0}, 4); /* BAD_OFFSET */
    typed(&s, LP_TYPE_FLASH_ERASE, (const uint8_t[]){0, 0, 0, 0}, 4); /* NO_UPDATE */
    begin_patched(&s, 0x01);
    s16(&s, 2); /* board_id: WRONG_BOARD */
    begin_patched(&s, 0x02);
    s32(&s, 0x0800C000u); /* load_address (the STM32F4 slot's): BAD_VALUE */
    begin_patched(&s, 0x08);
    s32(&s, 0xFFFFFFFFu); /* payload_size: TOO_LARGE */
    begin_patched(&s, 0x20);
    s8(&s, 3);
    s16(&s, 1); /* flags: BAD_VALUE */
    begin_patched(&s, 0x80);
    s8(&s, 0x11); /* header CRC: BAD_VALUE */
    typed(&s, LP_TYPE_UPDATE_BEGIN, (const uint8_t[]){1, 2, 3}, 3); /* BAD_LENGTH */
    s8(&s, SEL_TYPED_AS_IS(type_index(LP_TYPE_UPDATE_BEGIN)));
    s8(&s, 36);
    for (unsigned i = 0; i < 36; i++) {
        s8(&s, 0); /* BAD_VALUE: no magic, and the header CRC as given */
    }
    typed(&s, LP_TYPE_ENTER_BOOTLOADER, (const uint8_t[]){'B', 'O', 'O', 'T'}, 4);
    typed(&s, LP_TYPE_ENTER_BOOTLOADER, (const uint8_t[]){'B', 'O', 'O', 'X'}, 4);
    typed(&s, LP_TYPE_PING, (const uint8_t[]){0, 1, 0, 2, 0xFF}, 5);
    typed(&s, LP_TYPE_HELLO, (const uint8_t[]){0}, 1);    /* BAD_VERSION */
    typed(&s, LP_TYPE_HELLO, (const uint8_t[]){1, 1}, 2); /* BAD_LENGTH */
    any_type(&s, 0x10); /* WRONG_MODE */
    any_type(&s, 0x12); /* UNKNOWN_TYPE, and the rest too */
    any_type(&s, 0x90);
    any_type(&s, 0x38);
    s8(&s, SEL_CORRUPT);
    s16(&s, 3);
    s8(&s, 0x40);
    hello(&s); /* BAD_CRC */
    s8(&s, SEL_RAW);
    s8(&s, 7);
    for (uint8_t i = 0; i < 7; i++) {
        s8(&s, (const uint8_t[]){5, 1, 2, 0, 0, 7, 0}[i]); /* FRAMING, an empty frame, FRAMING */
    }
    s8(&s, SEL_CLOCK);
    s32(&s, 0x0FFFFFFFu);
    s8(&s, SEL_CLOCK);
    s32(&s, 123456);
    empty(&s, LP_TYPE_GET_STATS); /* the counters and the uptime across the wrap */
    begin(&s);
    s8(&s, SEL_WRITE_BAD_CRC);
    s16(&s, 0);
    s16(&s, 64);                         /* CHUNK_CRC */
    image_write(&s, IMG_SIZE - 10, 100); /* BAD_OFFSET */
    s8(&s, SEL_WRITE_AT_END);
    s16(&s, 0);
    s16(&s, 100); /* ending at the payload's end: ACK (the bytes are there) */
    s8(&s, SEL_WRITE_AT_END);
    s16(&s, 1);
    s16(&s, 100); /* one past it: BAD_OFFSET */
    image_write(&s, 0, 0);               /* BAD_LENGTH */
    empty(&s, LP_TYPE_UPDATE_VERIFY);    /* VERIFY_FAILED: the cleared bit */
    image_write(&s, 4096, CHUNK);        /* FLASH_ERROR: that bit needs 0 -> 1 */
    s8(&s, SEL_CORRUPT);
    s16(&s, 0);
    s8(&s, 0);
    s8(&s, SEL_ERASE(0)); /* FLASH_ERROR: the port refuses the erase */
    s8(&s, SEL_CORRUPT);
    s16(&s, 0);
    s8(&s, 0);
    begin(&s); /* FLASH_ERROR: the record is not erased, the session is gone */
    image_write(&s, 0, 16); /* NO_UPDATE */
    get_slot(&s, 9);
    get_slot(&s, 10);
    get_slot(&s, 0xFFFF);
    empty(&s, LP_TYPE_GET_STATS);
    empty(&s, LP_TYPE_RESET);
    empty(&s, LP_TYPE_GET_STATS);
    save(dir, "refusals", &s);

    /* The build's stamp, as the decoder's seed directory has. */
    char path[4096];
    snprintf(path, sizeof path, "%s/.stamp", dir);
    FILE *f = fopen(path, "wb");
    if (f == NULL || fclose(f) != 0) {
        return 1;
    }
    return 0;
}

#else /* the fuzz target */

#include "lp_crc32.h"
#include "lp_decoder.h"
#include "lp_host.h"
#include "lp_image.h"
#include "lp_messages.h"
#include "lp_packet.h"
#include "lp_port.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* ld --wrap: the bootloader's calls land in __wrap_*, which check them and call __real_*; the
 * harness itself uses __real_* (its own setup and reads are not the bootloader's). */
int __real_lp_port_flash_erase(uint32_t offset, uint32_t len);
int __real_lp_port_flash_write(uint32_t offset, const uint8_t *data, uint32_t len);
int __real_lp_port_flash_read(uint32_t offset, uint8_t *data, uint32_t len);
size_t __real_lp_port_link_write(const uint8_t *buf, size_t len);
int __wrap_lp_port_flash_erase(uint32_t offset, uint32_t len);
int __wrap_lp_port_flash_write(uint32_t offset, const uint8_t *data, uint32_t len);
int __wrap_lp_port_flash_read(uint32_t offset, uint8_t *data, uint32_t len);
size_t __wrap_lp_port_link_write(const uint8_t *buf, size_t len);

#define REQUIRE(cond)                                                                            \
    do {                                                                                         \
        if (!(cond)) {                                                                           \
            abort();                                                                             \
        }                                                                                        \
    } while (0)

#define W LP_BOOT_WRITE_WINDOW
#define NO_FRAME 0xFFFFu
#define MAGIC 0x5746504Cu
#define HDR 36u
#define MAX_SECTORS 16u
#define DEV_CAPACITY LP_MAX_PACKET(LP_BOOT_MAX_PAYLOAD) /* as lp_boot.c sizes its decoder */
#define REPLY_MAX (LP_BOOT_MAX_PAYLOAD > 1024u ? LP_BOOT_MAX_PAYLOAD : 1024u)
#define PAYLOAD_MAX (LP_BOOT_MAX_PAYLOAD + 8u) /* up to 8 past max_payload: OVERSIZE */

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
static uint32_t get16(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8; }
static uint32_t get32(const uint8_t *p) { return get16(p) | get16(p + 2) << 16; }

/* ---- the harness image and its header, written from FIRMWARE_IMAGE.md's table ---- */

typedef struct {
    uint32_t magic;
    uint16_t format_version, header_size, board_id, flags;
    uint32_t layout_id, firmware_version, payload_size, payload_crc, load_address;
} header_fields;

static uint8_t img[IMG_SIZE];
static header_fields img_fields;
static uint8_t img_header[HDR];

static void write_header(uint8_t out[HDR], const header_fields *f)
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

/* The image as the host pads it: 0xFF (erased) past its end. */
static uint8_t stream_byte(uint32_t i) { return i < IMG_SIZE ? img[i] : 0xFFu; }

/* ---- state: the harness's view of the port, the link, and its model of the bootloader ---- */

typedef struct {
    bool pending;         /* taken from the mirror, not yet answered */
    lp_decode_result kind; /* LP_DEC_PACKET or the decoder error */
    lp_packet p;          /* payload in the mirror's storage, untouched until answered */
    lp_error dec;         /* lp_msg_decode of p (UNKNOWN_TYPE for device types) */
    lp_msg msg;
    bool mod_failed;      /* an erase or write for it was refused by the port */
    bool erased_record, erased_sector;
} event;

static struct {
    uint32_t rec_off, rec_size, slot_base, slot_size, sector_count;
    uint32_t sec_off[MAX_SECTORS], sec_size[MAX_SECTORS]; /* slot sectors, from the slot's start */
    /* The sectors' CRCs for SLOT: the device computes 992 KB per GET_SLOT, the model only what
     * changed since (the erased value of each size is computed once). */
    uint32_t sec_crc[MAX_SECTORS], sec_erased_crc[MAX_SECTORS];
    bool sec_crc_ok[MAX_SECTORS];

    /* host -> device: what this delivery sent, and a decoder of the device's capacity over it */
    uint8_t sent[LP_HOST_PIPE_SIZE];
    size_t sent_len, sent_pos;
    lp_decoder mirror;
    uint8_t mirror_buf[DEV_CAPACITY];
    event ev;
    uint16_t host_seq;
    struct {
        bool on;
        uint16_t pos;
        uint8_t mask;
    } corrupt;
    struct {
        bool on;
        uint16_t keep; /* bytes a failing write still programs */
    } fault;

    /* device -> host */
    lp_decoder replies;
    uint8_t reply_buf[LP_MAX_PACKET(REPLY_MAX)];
    bool reply_mid; /* the last byte the device wrote was not a delimiter */
    bool seq_known;
    uint16_t dev_seq;

    /* the model */
    struct {
        bool active;
        uint8_t header[HDR];
        uint32_t size, crc;
    } session;
    uint32_t crc_errors, framing_errors, naks;
    uint64_t elapsed_us;
    uint32_t last_now;
    uint8_t record[HDR]; /* the record sector's header bytes after the last reply */
    bool expect_start, expect_reset;
    unsigned resets;
} h;

static bool in_flash(uint32_t offset, uint32_t len)
{
    return offset <= LP_HOST_FLASH_SIZE && len <= LP_HOST_FLASH_SIZE - offset;
}

static void flash_get(uint32_t at, uint8_t *out, uint32_t len)
{
    REQUIRE(__real_lp_port_flash_read(at, out, len) == 0);
}

static uint32_t flash_crc(uint32_t at, uint32_t len)
{
    static uint8_t buf[4096];
    uint32_t c = 0;
    while (len > 0) {
        uint32_t n = len < sizeof buf ? len : (uint32_t)sizeof buf;
        flash_get(at, buf, n);
        c = lp_crc32_update(c, buf, n);
        at += n;
        len -= n;
    }
    return c;
}

static bool flash_is(uint32_t at, const uint8_t *data, uint32_t len)
{
    uint8_t buf[256];
    for (uint32_t done = 0; done < len;) {
        uint32_t n = len - done < sizeof buf ? len - done : (uint32_t)sizeof buf;
        flash_get(at + done, buf, n);
        if (memcmp(buf, data + done, n) != 0) {
            return false;
        }
        done += n;
    }
    return true;
}

static uint8_t erased[4096]; /* 0xFF: set up once */

/* memcmp, not a byte loop: the fuzzer's compare tracing would make 128 KB checks costly. */
static bool flash_erased(uint32_t at, uint32_t len)
{
    uint8_t buf[sizeof erased];
    for (uint32_t done = 0; done < len;) {
        uint32_t n = len - done < sizeof buf ? len - done : (uint32_t)sizeof buf;
        flash_get(at + done, buf, n);
        if (memcmp(buf, erased, n) != 0) {
            return false;
        }
        done += n;
    }
    return true;
}

/* Cached by length: the fuzzer keeps reusing a few (the slot's size give or take a few), and
 * one of them costs 992 KB of CRC. */
static uint32_t stream_crc(uint32_t len)
{
    static struct {
        bool ok;
        uint32_t len, crc;
    } cache[64];
    uint32_t slot = (len ^ len >> 6 ^ len >> 12) % 64u;
    if (cache[slot].ok && cache[slot].len == len) {
        return cache[slot].crc;
    }
    uint32_t n = len < IMG_SIZE ? len : IMG_SIZE;
    uint32_t c = lp_crc32_update(0, img, n);
    for (uint32_t rest = len - n; rest > 0;) {
        uint32_t k = rest < sizeof erased ? rest : (uint32_t)sizeof erased;
        c = lp_crc32_update(c, erased, k);
        rest -= k;
    }
    cache[slot].ok = true;
    cache[slot].len = len;
    cache[slot].crc = c;
    return c;
}

/* UPDATE_BEGIN's verdict on a header, in SPEC section 8's order, independently of lp_image.c. */
static lp_error header_verdict(const uint8_t *b, size_t len)
{
    if (len != HDR) {
        return LP_ERR_BAD_LENGTH;
    }
    if (get32(b) != MAGIC || get16(b + 4) != 1u || get16(b + 6) != HDR || get32(b + 32) != lp_crc32_update(0, b, 32) ||
        get16(b + 10) != 0u) {
        return LP_ERR_BAD_VALUE;
    }
    if (get16(b + 8) != lp_port_board_id()) {
        return LP_ERR_WRONG_BOARD;
    }
    if (get32(b + 28) != lp_port_slot_address()) {
        return LP_ERR_BAD_VALUE;
    }
    uint32_t size = get32(b + 20);
    return size == 0 || size > h.slot_size ? LP_ERR_TOO_LARGE : LP_OK;
}

/* The slot as the reset decision sees it (SPEC section 8, "Which program runs"). */
static lp_image_state model_state(uint8_t record[HDR])
{
    uint8_t b[HDR];
    flash_get(h.rec_off, b, HDR);
    if (record != NULL) {
        memcpy(record, b, HDR);
    }
    if (header_verdict(b, HDR) != LP_OK) {
        return LP_IMAGE_NONE;
    }
    return flash_crc(h.slot_base, get32(b + 20)) == get32(b + 24) ? LP_IMAGE_VALID : LP_IMAGE_INVALID;
}

/* Where the model and lp_image.c decide something together (a start, the reset decision): both
 * must say the same. Elsewhere the replies carry lp_image.c's verdict (INFO layout_id, SLOT
 * image_state, BOOT), and the model alone is enough: a whole-slot payload costs 992 KB a CRC. */
static lp_image_state slot_state_both(void)
{
    lp_image_state s = model_state(NULL);
    REQUIRE(lp_image_slot_state(NULL) == s);
    return s;
}

static bool slot_sector(uint32_t offset, uint32_t *size)
{
    for (uint32_t i = 0; i < h.sector_count; i++) {
        if (h.sec_off[i] == offset) {
            *size = h.sec_size[i];
            return true;
        }
    }
    return false;
}

/* Every change of the flash (the device's and the harness's own) passes here. */
static void sectors_changed(uint32_t at, uint32_t len)
{
    for (uint32_t i = 0; i < h.sector_count; i++) {
        uint32_t lo = h.slot_base + h.sec_off[i];
        if (len > 0 && at < lo + h.sec_size[i] && lo < at + len) {
            h.sec_crc_ok[i] = false;
        }
    }
}

static uint32_t sector_crc(uint32_t i)
{
    if (!h.sec_crc_ok[i]) {
        h.sec_crc[i] = flash_crc(h.slot_base + h.sec_off[i], h.sec_size[i]);
        h.sec_crc_ok[i] = true;
    }
    return h.sec_crc[i];
}

/* ---- requests: the mirror decoder yields the event the device is handling ---- */

static bool current_event(void)
{
    if (h.ev.pending) {
        return true;
    }
    while (h.sent_pos < h.sent_len) {
        lp_decode_result r = lp_decoder_push(&h.mirror, h.sent[h.sent_pos++]);
        if (r == LP_DEC_NONE) {
            continue;
        }
        event *e = &h.ev;
        memset(e, 0, sizeof *e);
        e->pending = true;
        e->kind = r;
        if (r == LP_DEC_PACKET) {
            e->p = *lp_decoder_packet(&h.mirror);
            e->dec = e->p.type & 0x80u ? LP_ERR_UNKNOWN_TYPE
                                       : lp_msg_decode(e->p.type, e->p.payload, e->p.payload_len, &e->msg);
        }
        return true;
    }
    return false;
}

/* An erase or write by the bootloader: only what the request being handled calls for, judged
 * before the port runs it, so a wrong one cannot hide behind the port's refusal. */
static void check_change(bool erase, uint32_t at, uint32_t len)
{
    REQUIRE(in_flash(at, len));
    REQUIRE(current_event()); /* flash changes only while a request is handled */
    const event *e = &h.ev;
    REQUIRE(e->kind == LP_DEC_PACKET && e->dec == LP_OK);
    const lp_msg *m = &e->msg;
    uint32_t size = 0;
    switch (e->p.type) {
    case LP_TYPE_UPDATE_BEGIN:
        REQUIRE(erase && at == h.rec_off && len == h.rec_size);
        REQUIRE(header_verdict(m->update_begin.data, m->update_begin.data_len) == LP_OK);
        h.ev.erased_record = true;
        return;
    case LP_TYPE_FLASH_ERASE:
        REQUIRE(erase && h.session.active && slot_sector(m->flash_erase.offset, &size));
        REQUIRE(at == h.slot_base + m->flash_erase.offset && len == size);
        h.ev.erased_sector = true;
        return;
    case LP_TYPE_FLASH_WRITE: {
        const lp_msg_flash_write *f = &m->flash_write;
        REQUIRE(!erase && h.session.active && f->data_len > 0);
        REQUIRE(lp_crc32_update(0, f->data, f->data_len) == f->data_crc);
        REQUIRE(f->offset <= h.session.size && f->data_len <= h.session.size - f->offset);
        uint32_t from = h.slot_base + f->offset;
        REQUIRE(at >= from && len <= f->data_len && at - from <= f->data_len - len);
        return;
    }
    case LP_TYPE_UPDATE_VERIFY:
        REQUIRE(!erase && h.session.active && at >= h.rec_off && len <= HDR && at - h.rec_off <= HDR - len);
        REQUIRE(flash_crc(h.slot_base, h.session.size) == h.session.crc); /* the record goes last */
        return;
    default: abort();
    }
}

int __wrap_lp_port_flash_erase(uint32_t offset, uint32_t len)
{
    check_change(true, offset, len);
    sectors_changed(offset, len);
    if (h.fault.on) {
        h.fault.on = false;
        h.ev.mod_failed = true;
        return -1;
    }
    int rc = __real_lp_port_flash_erase(offset, len);
    h.ev.mod_failed |= rc != 0;
    return rc;
}

int __wrap_lp_port_flash_write(uint32_t offset, const uint8_t *data, uint32_t len)
{
    check_change(false, offset, len);
    sectors_changed(offset, len);
    if (h.fault.on) {
        /* A flash that gives up part-way (a brown-out, a worn cell): some bytes changed, -1. */
        h.fault.on = false;
        h.ev.mod_failed = true;
        (void)__real_lp_port_flash_write(offset, data, h.fault.keep < len ? h.fault.keep : len);
        return -1;
    }
    int rc = __real_lp_port_flash_write(offset, data, len);
    h.ev.mod_failed |= rc != 0;
    return rc;
}

int __wrap_lp_port_flash_read(uint32_t offset, uint8_t *data, uint32_t len)
{
    REQUIRE(in_flash(offset, len));
    return __real_lp_port_flash_read(offset, data, len);
}

/* ---- replies: each one checked against the model as the device writes it ---- */

static void want_ack(lp_msg *w, const event *e)
{
    w->type = LP_TYPE_ACK;
    w->ack.acked_seq = e->p.seq;
    w->ack.acked_type = e->p.type;
    w->ack.credits = (uint8_t)W;
    w->ack.frame_id = NO_FRAME;
}

static void want_nak(lp_msg *w, uint16_t seq, uint8_t type, lp_error error)
{
    w->type = LP_TYPE_NAK;
    w->nak.acked_seq = seq;
    w->nak.acked_type = type;
    w->nak.error = (uint8_t)error;
    w->nak.credits = (uint8_t)W;
    w->nak.frame_id = NO_FRAME;
}

static void want_result(lp_msg *w, const event *e, lp_error error)
{
    if (error == LP_OK) {
        want_ack(w, e);
    } else {
        want_nak(w, e->p.seq, e->p.type, error);
    }
}

static uint8_t slot_entries[LP_UPDATE_SLOT_SECTORS_PER_REPLY * LP_UPDATE_SLOT_SECTOR_SIZE];

static void want_slot(lp_msg *w, const event *e)
{
    uint8_t rec[HDR];
    lp_image_state state = model_state(rec);
    uint16_t first = e->msg.get_slot.first;
    uint32_t k = first < h.sector_count ? h.sector_count - first : 0u;
    if (k > LP_UPDATE_SLOT_SECTORS_PER_REPLY) {
        k = LP_UPDATE_SLOT_SECTORS_PER_REPLY;
    }
    w->type = LP_TYPE_SLOT;
    w->slot.acked_seq = e->p.seq;
    w->slot.slot_size = h.slot_size;
    w->slot.image_state = (uint8_t)state;
    if (state != LP_IMAGE_NONE) {
        w->slot.image_version = get32(rec + 16);
        w->slot.image_layout_id = get32(rec + 12);
    }
    w->slot.sector_count = (uint16_t)h.sector_count;
    w->slot.first = first;
    for (uint32_t i = 0; i < k; i++) {
        lp_slot_sector s = {h.sec_off[first + i], h.sec_size[first + i], sector_crc(first + i)};
        lp_msg_slot_put_sector(slot_entries, i, &s);
    }
    w->slot.sectors = k > 0 ? slot_entries : NULL;
    w->slot.sectors_count = k;
}

/* The request's reply per SPEC section 8, and what it does to the model. */
static void want_update(lp_msg *w, const event *e)
{
    const lp_msg *m = &e->msg;
    uint32_t size = 0;
    switch (e->p.type) {
    case LP_TYPE_ENTER_BOOTLOADER:
        want_result(w, e, m->enter_bootloader.key == LP_UPDATE_ENTER_BOOTLOADER_KEY ? LP_OK : LP_ERR_BAD_VALUE);
        return;
    case LP_TYPE_GET_SLOT: want_slot(w, e); return;
    case LP_TYPE_UPDATE_BEGIN: {
        lp_error v = header_verdict(m->update_begin.data, m->update_begin.data_len);
        if (v == LP_OK) {
            REQUIRE(e->erased_record); /* the record goes first */
            if (e->mod_failed) {
                v = LP_ERR_FLASH_ERROR;
            } else {
                REQUIRE(flash_erased(h.rec_off, h.rec_size));
            }
        }
        /* SPEC: a later UPDATE_BEGIN starts over, also a refused one (a wrong length too). */
        h.session.active = v == LP_OK;
        if (v == LP_OK) {
            memcpy(h.session.header, m->update_begin.data, HDR);
            h.session.size = get32(h.session.header + 20);
            h.session.crc = get32(h.session.header + 24);
        }
        want_result(w, e, v);
        return;
    }
    case LP_TYPE_FLASH_ERASE: {
        lp_error v = !slot_sector(m->flash_erase.offset, &size) ? LP_ERR_BAD_OFFSET
                     : !h.session.active                      ? LP_ERR_NO_UPDATE
                                                              : LP_OK;
        if (v == LP_OK) {
            REQUIRE(e->erased_sector);
            if (e->mod_failed) {
                v = LP_ERR_FLASH_ERROR;
            } else {
                REQUIRE(flash_erased(h.slot_base + m->flash_erase.offset, size));
            }
        }
        want_result(w, e, v);
        return;
    }
    case LP_TYPE_FLASH_WRITE: {
        const lp_msg_flash_write *f = &m->flash_write;
        lp_error v = f->data_len == 0                                         ? LP_ERR_BAD_LENGTH
                     : lp_crc32_update(0, f->data, f->data_len) != f->data_crc ? LP_ERR_CHUNK_CRC
                     : !h.session.active                                     ? LP_ERR_NO_UPDATE
                     : f->offset > h.session.size || f->data_len > h.session.size - f->offset ? LP_ERR_BAD_OFFSET
                                                                                             : LP_OK;
        /* A refused write is an error even when the bytes happen to be right; otherwise (NOR)
         * they read back as written exactly when no bit needed 0 -> 1. */
        if (v == LP_OK && (e->mod_failed || !flash_is(h.slot_base + f->offset, f->data, (uint32_t)f->data_len))) {
            v = LP_ERR_FLASH_ERROR;
        }
        want_result(w, e, v);
        return;
    }
    case LP_TYPE_UPDATE_VERIFY: {
        lp_error v = !h.session.active                                      ? LP_ERR_NO_UPDATE
                     : flash_crc(h.slot_base, h.session.size) != h.session.crc ? LP_ERR_VERIFY_FAILED
                                                                           : LP_OK;
        if (v == LP_OK && (e->mod_failed || !flash_is(h.rec_off, h.session.header, HDR))) {
            v = LP_ERR_FLASH_ERROR;
        }
        if (v == LP_OK) {
            REQUIRE(model_state(NULL) == LP_IMAGE_VALID); /* bootable now */
        }
        want_result(w, e, v);
        return;
    }
    case LP_TYPE_BOOT:
        if (model_state(NULL) == LP_IMAGE_VALID) {
            want_ack(w, e);
            h.expect_start = true;
        } else {
            want_nak(w, e->p.seq, e->p.type, LP_ERR_NO_IMAGE);
        }
        return;
    case LP_TYPE_RESET:
        want_ack(w, e);
        h.expect_reset = true;
        return;
    default: abort(); /* a host type the codec knows that none of the cases above handles */
    }
}

static void want_reply(lp_msg *w, const event *e)
{
    if (e->kind != LP_DEC_PACKET) {
        /* The decoder's errors are NAKed with seq and type 0: they are not trusted (SPEC 1). */
        if (e->kind == LP_DEC_ERR_BAD_CRC) {
            h.crc_errors++;
        } else {
            h.framing_errors++;
        }
        want_nak(w, 0, 0, (lp_error)e->kind);
        return;
    }
    uint8_t t = e->p.type;
    if (t >= 0x10u && t <= 0x2Fu && lp_msg_fixed_len(t) >= 0) {
        want_nak(w, e->p.seq, t, LP_ERR_WRONG_MODE);
        return;
    }
    if (e->dec != LP_OK) {
        want_nak(w, e->p.seq, t, e->dec);
        return;
    }
    switch (t) {
    case LP_TYPE_HELLO: {
        if (e->msg.hello.host_version < 1) {
            want_nak(w, e->p.seq, t, LP_ERR_BAD_VERSION);
            return;
        }
        uint8_t rec[HDR];
        lp_image_state state = model_state(rec);
        w->type = LP_TYPE_INFO;
        w->info.protocol_version = LP_PROTOCOL_VERSION;
        w->info.flags = LP_INFO_FLAG_BOOTLOADER_PRESENT | LP_INFO_FLAG_IN_BOOTLOADER;
        w->info.board_id = lp_port_board_id();
        w->info.firmware_version = LP_BOOT_VERSION;
        w->info.layout_id = state == LP_IMAGE_VALID ? get32(rec + 12) : 0u;
        w->info.max_payload = (uint16_t)LP_BOOT_MAX_PAYLOAD;
        w->info.frame_buffers = (uint8_t)W;
        w->info.protocol_minor = 1; /* SPEC 1.1: INFO names its HELLO; credits are the window */
        w->info.acked_seq = e->p.seq;
        w->info.credits = (uint8_t)W;
        return;
    }
    case LP_TYPE_PING:
        w->type = LP_TYPE_PONG;
        w->pong.data = e->msg.ping.data;
        w->pong.data_len = e->msg.ping.data_len;
        return;
    case LP_TYPE_GET_STATS:
        w->type = LP_TYPE_STATS;
        w->stats.crc_errors = h.crc_errors;
        w->stats.framing_errors = h.framing_errors;
        w->stats.naks_sent = h.naks;
        w->stats.uptime_ms = (uint32_t)(h.elapsed_us / 1000u);
        w->stats.shown_frame_id = NO_FRAME;
        w->stats.credits = (uint8_t)W;
        w->stats.acked_seq = e->p.seq; /* SPEC 1.1 */
        return;
    default: want_update(w, e); return;
    }
}

static void on_reply(const lp_packet *rp)
{
    REQUIRE(rp->type & 0x80u);
    lp_msg got;
    REQUIRE(lp_msg_decode(rp->type, rp->payload, rp->payload_len, &got) == LP_OK);
    REQUIRE(!h.seq_known || rp->seq == h.dev_seq); /* SPEC 1: +1 per packet */
    h.dev_seq = (uint16_t)(rp->seq + 1u);
    h.seq_known = true;
    REQUIRE(!h.expect_start && !h.expect_reset); /* nothing after the hand-over's ACK */
    REQUIRE(current_event());                    /* a reply answers a request */
    event *e = &h.ev;

    lp_msg want;
    memset(&want, 0, sizeof want);
    want_reply(&want, e);
    static uint8_t enc[REPLY_MAX];
    ptrdiff_t n = lp_msg_encode(&want, enc, sizeof enc);
    REQUIRE(n >= 0 && rp->type == want.type && (size_t)n == rp->payload_len);
    REQUIRE(memcmp(enc, rp->payload, (size_t)n) == 0);
    /* A refused erase or write is never an ACK. */
    REQUIRE(!e->mod_failed || (want.type == LP_TYPE_NAK && want.nak.error == LP_ERR_FLASH_ERROR));
    if (want.type == LP_TYPE_NAK) {
        h.naks++;
    }

    /* The record sector changes only to erased (UPDATE_BEGIN) or, in UPDATE_VERIFY, to the
     * session's header with the slot VALID: never to something that would boot an unchecked
     * image. A write the port refused may leave the header cut short; then it must not parse. */
    uint8_t rec[HDR];
    flash_get(h.rec_off, rec, HDR);
    if (memcmp(rec, h.record, HDR) != 0) {
        if (memcmp(rec, erased, HDR) == 0) {
            REQUIRE(e->kind == LP_DEC_PACKET && e->p.type == LP_TYPE_UPDATE_BEGIN);
        } else {
            REQUIRE(e->kind == LP_DEC_PACKET && e->p.type == LP_TYPE_UPDATE_VERIFY);
            if (header_verdict(rec, HDR) == LP_OK) {
                REQUIRE(memcmp(rec, h.session.header, HDR) == 0 && model_state(NULL) == LP_IMAGE_VALID);
            } else {
                REQUIRE(e->mod_failed && want.type == LP_TYPE_NAK);
            }
        }
        memcpy(h.record, rec, HDR);
    }
    e->pending = false;
}

size_t __wrap_lp_port_link_write(const uint8_t *buf, size_t len)
{
    size_t n = __real_lp_port_link_write(buf, len);
    REQUIRE(n == len); /* the harness empties the pipe at every write: it never fills */
    uint8_t b[256];
    for (size_t k; (k = lp_host_pipe_recv(b, sizeof b)) > 0;) {
        for (size_t i = 0; i < k; i++) {
            lp_decode_result r = lp_decoder_push(&h.replies, b[i]);
            REQUIRE(r == LP_DEC_NONE || r == LP_DEC_PACKET);
            if (r == LP_DEC_PACKET) {
                on_reply(lp_decoder_packet(&h.replies));
            }
            h.reply_mid = b[i] != 0;
        }
    }
    return n;
}

/* ---- the board: power on, the bootloader's (re)start, polling ---- */

/* What a reset resets: the bootloader, the link, and the host's view of both. The flash stays. */
static void bootloader_start(void)
{
    lp_host_on_reset(NULL);
    lp_host_set_link_pipe(); /* bytes in flight are lost, as with a reset */
    (void)lp_port_take_boot_request();
    (void)lp_host_take_start_request();
    h.resets = lp_host_reset_count();
    h.sent_len = h.sent_pos = 0;
    lp_decoder_init(&h.mirror, h.mirror_buf, sizeof h.mirror_buf);
    lp_decoder_init(&h.replies, h.reply_buf, sizeof h.reply_buf);
    memset(&h.ev, 0, sizeof h.ev);
    h.reply_mid = false;
    h.seq_known = false;
    memset(&h.session, 0, sizeof h.session);
    h.crc_errors = h.framing_errors = h.naks = 0;
    h.elapsed_us = 0;
    h.last_now = lp_port_micros();
    h.expect_start = h.expect_reset = false;
    flash_get(h.rec_off, h.record, HDR);
    lp_boot_init();
}

/* The harness's own writes (a debugger's), around the bootloader. */
static void preset_write(uint32_t at, const uint8_t *data, uint32_t len)
{
    REQUIRE(__real_lp_port_flash_write(at, data, len) == 0);
    sectors_changed(at, len);
}

static void install(const uint8_t header[HDR])
{
    preset_write(h.slot_base, img, IMG_SIZE);
    preset_write(h.rec_off, header, HDR);
}

static void geometry_and_image_once(void)
{
    static bool done;
    if (done) {
        return;
    }
    done = true;
    REQUIRE(lp_port_flash_sector(0, &h.rec_off, &h.rec_size));
    h.slot_base = h.rec_off + h.rec_size;
    h.slot_size = (uint32_t)lp_port_flash_size() - h.slot_base;
    uint32_t at, size;
    for (h.sector_count = 0; lp_port_flash_sector(h.sector_count + 1u, &at, &size); h.sector_count++) {
        REQUIRE(h.sector_count < MAX_SECTORS);
        h.sec_off[h.sector_count] = at - h.slot_base;
        h.sec_size[h.sector_count] = size;
    }
    lp_host_flash_clear();
    for (uint32_t i = 0; i < h.sector_count; i++) {
        h.sec_erased_crc[i] = flash_crc(h.slot_base + h.sec_off[i], h.sec_size[i]);
    }
    memset(erased, 0xFF, sizeof erased);
    /* Seeded content with runs of 0x00 and 0xFF, so that erased and zero bytes are both in it. */
    uint32_t s = 0x9E3779B9u;
    for (uint32_t i = 0; i < IMG_SIZE; i++) {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        img[i] = (i / 700u) % 5u == 1u ? 0xFFu : (i / 900u) % 7u == 2u ? 0x00u : (uint8_t)s;
    }
    img_fields = (header_fields){MAGIC, 1, HDR, lp_port_board_id(), 0, 0x1A2B3C4Du, 0x00010203u, IMG_SIZE,
                                 lp_crc32_update(0, img, IMG_SIZE), lp_port_slot_address()};
    write_header(img_header, &img_fields);
}

static void power_on(uint8_t setup)
{
    lp_host_set_has_bootloader(1);
    lp_host_clock_virtual(setup & 4u ? 0xFFFF0000u : 1000u);
    lp_host_flash_clear();
    memcpy(h.sec_crc, h.sec_erased_crc, sizeof h.sec_crc);
    memset(h.sec_crc_ok, 1, sizeof h.sec_crc_ok);
    switch (setup & 3u) {
    case 1: install(img_header); break;
    case 2: {
        install(img_header);
        uint32_t i = 5000;
        while (img[i] == 0) {
            i++;
        }
        uint8_t lower = (uint8_t)(img[i] & (img[i] - 1u));
        preset_write(h.slot_base + i, &lower, 1);
        break;
    }
    case 3: {
        uint8_t bad[HDR];
        memcpy(bad, img_header, HDR);
        bad[33] ^= 0x5Au;
        install(bad);
        break;
    }
    default: break;
    }
    h.host_seq = (uint16_t)((setup >> 3) << 11);
    h.corrupt.on = false;
    h.fault.on = false;
    bootloader_start();
}

/* One main-loop turn; true when the bootloader handed over (and was started again). */
static bool poll_once(void)
{
    uint32_t now = lp_port_micros();
    h.elapsed_us += (uint32_t)(now - h.last_now);
    h.last_now = now;
    lp_boot_poll();
    bool started = lp_host_take_start_request();
    bool reset = lp_host_reset_count() != h.resets;
    REQUIRE(started == h.expect_start && reset == h.expect_reset);
    if (started) {
        REQUIRE(slot_state_both() == LP_IMAGE_VALID);
    }
    if (reset) {
        /* The reset vector: the application runs exactly when the slot is VALID. */
        REQUIRE(lp_boot_should_start_application() == (slot_state_both() == LP_IMAGE_VALID));
    }
    if (!started && !reset) {
        return false;
    }
    /* The application would run now; the harness goes on with a bootloader started again, as
     * after ENTER_BOOTLOADER (the application is not under test here). */
    bootloader_start();
    return true;
}

/* Sends what the records built, polls until the bootloader read it all, and checks that every
 * request was answered. */
static void deliver(void)
{
    REQUIRE(lp_host_pipe_send(h.sent, h.sent_len) == h.sent_len);
    for (int i = 0;; i++) {
        REQUIRE(i < 64); /* each poll reads about one largest packet: far fewer suffice */
        if (poll_once()) {
            return; /* the rest was dropped with the reset */
        }
        if (lp_host_pipe_unread() == 0) {
            break;
        }
    }
    REQUIRE(!current_event());
    REQUIRE(!h.reply_mid);
    h.sent_len = h.sent_pos = 0;
}

/* ---- the input ---- */

typedef struct {
    const uint8_t *p;
    size_t n;
} input;

static uint8_t in8(input *in)
{
    if (in->n == 0) {
        return 0;
    }
    in->n--;
    return *in->p++;
}
static uint16_t in16(input *in)
{
    uint16_t lo = in8(in);
    return (uint16_t)(lo | in8(in) << 8);
}
static uint32_t in32(input *in)
{
    uint32_t lo = in16(in);
    return lo | (uint32_t)in16(in) << 16;
}

static void append(const uint8_t *bytes, size_t n)
{
    REQUIRE(n <= sizeof h.sent - h.sent_len); /* a burst is far below the pipe's size */
    memcpy(h.sent + h.sent_len, bytes, n);
    h.sent_len += n;
}

static void append_packet(uint8_t *wire, size_t n)
{
    REQUIRE(n > 0);
    if (h.corrupt.on) {
        wire[h.corrupt.pos % n] ^= h.corrupt.mask;
        h.corrupt.on = false;
    }
    append(wire, n);
}

static uint8_t wire[LP_WIRE_MAX(PAYLOAD_MAX + 64u)];

static void append_msg(const lp_msg *m)
{
    append_packet(wire, lp_msg_encode_packet(m, h.host_seq++, wire, sizeof wire));
}

static void typed_record(input *in, uint8_t sel)
{
    static uint8_t payload[PAYLOAD_MAX];
    uint8_t idx = sel & 0x1Fu;
    uint8_t type = idx < 16u ? idx : idx < 24u ? (uint8_t)(0x30u + idx - 16u) : in8(in);
    size_t len = in8(in);
    if (len >= 0xF8u) {
        len = in16(in) % (PAYLOAD_MAX + 1u);
    }
    for (size_t i = 0; i < len; i++) {
        payload[i] = in8(in);
    }
    if (sel >> 5 < 2) {
        if (type == LP_TYPE_FLASH_WRITE && len >= 8u) {
            put32(payload + 4, lp_crc32_update(0, payload + 8, len - 8u));
        }
        if (type == LP_TYPE_UPDATE_BEGIN && len >= HDR) {
            put32(payload + 32, lp_crc32_update(0, payload, 32));
        }
    }
    append_packet(wire, lp_packet_encode(type, h.host_seq++, payload, len, wire, sizeof wire));
}

static void begin_record(input *in)
{
    uint8_t mask = in8(in);
    header_fields f = img_fields;
    if (mask & 0x01u) {
        f.board_id = in16(in);
    }
    if (mask & 0x02u) {
        f.load_address = in32(in);
    }
    switch (mask & 0x0Cu) {
    case 0x04u: f.payload_size = in16(in); break;
    case 0x08u: f.payload_size = in32(in); break;
    case 0x0Cu: f.payload_size = h.slot_size + (uint32_t)(int32_t)(int8_t)in8(in); break; /* its bound */
    default: break;
    }
    if (mask & 0x10u) {
        f.layout_id = in32(in);
        f.firmware_version = in32(in);
    }
    if (mask & 0x20u) {
        switch (in8(in) & 3u) {
        case 0: f.magic = in32(in); break;
        case 1: f.format_version = in16(in); break;
        case 2: f.header_size = in16(in); break;
        default: f.flags = in16(in); break;
        }
    }
    if (mask & 0x40u) {
        f.payload_crc = in32(in);
    } else if (f.payload_size != IMG_SIZE && f.payload_size <= h.slot_size) {
        f.payload_crc = stream_crc(f.payload_size);
    }
    static uint8_t header[HDR];
    write_header(header, &f);
    if (mask & 0x80u) {
        uint8_t x = in8(in);
        header[32u + (x & 3u)] ^= (uint8_t)(x | 1u);
    }
    lp_msg m = {.type = LP_TYPE_UPDATE_BEGIN};
    m.update_begin.data = header;
    m.update_begin.data_len = HDR;
    append_msg(&m);
}

static void append_image_write(uint32_t off, size_t n, uint32_t crc_xor)
{
    static uint8_t data[CHUNK + 1u];
    for (size_t i = 0; i < n; i++) {
        data[i] = stream_byte(off + (uint32_t)i);
    }
    lp_msg m = {.type = LP_TYPE_FLASH_WRITE};
    m.flash_write.offset = off;
    m.flash_write.data_crc = lp_crc32_update(0, data, n) ^ crc_xor;
    m.flash_write.data = data;
    m.flash_write.data_len = n;
    append_msg(&m);
}

static void write_record(input *in, uint8_t sel)
{
    uint32_t off = in16(in);
    size_t n = in16(in) % (CHUNK + 2u);
    uint32_t end = h.session.active ? h.session.size : IMG_SIZE;
    if (sel & 2u) {
        /* Relative to the payload's end, so that the bounds are easy to hit exactly. */
        int64_t at = (int64_t)end - (int64_t)n + (int8_t)(uint8_t)off;
        off = at < 0 ? 0u : at > (int64_t)UINT32_MAX ? UINT32_MAX : (uint32_t)at;
    }
    if (!(sel & 4u)) {
        append_image_write(off, n, sel & 1u);
        return;
    }
    /* The rest of the payload from off, chunk after chunk, W in flight as the host sends them:
     * a whole update is then four records, which mutations rarely break. At most 32 chunks
     * (the image's 17 and more): past the image the payload is erased already. */
    n = n == 0 ? CHUNK : n;
    for (unsigned k = 0; k < 32u && off < end; k++) {
        size_t len = end - off < n ? end - off : n;
        append_image_write(off, len, sel & 1u);
        off += (uint32_t)len;
        if ((k + 1u) % W == 0u) {
            deliver();
        }
    }
}

/* Builds one record into h.sent. Returns false for a burst selector (the caller decides). */
static bool build_record(input *in, uint8_t sel, bool in_burst)
{
    switch (sel >> 5) {
    case 0:
    case 1:
    case 2:
    case 3: typed_record(in, sel); return true;
    case 4: begin_record(in); return true;
    case 5: write_record(in, sel); return true;
    case 6: {
        lp_msg m = {.type = LP_TYPE_FLASH_ERASE};
        m.flash_erase.offset = h.sec_off[(sel & 0x1Fu) % h.sector_count];
        append_msg(&m);
        return true;
    }
    default: break;
    }
    switch ((sel >> 3) & 3u) {
    case 0: {
        uint8_t raw[255];
        size_t n = in8(in);
        for (size_t i = 0; i < n; i++) {
            raw[i] = in8(in);
        }
        append(raw, n);
        return true;
    }
    case 1: {
        uint16_t pos = in16(in);
        uint8_t mask = in8(in);
        if (mask == 0) {
            h.fault.on = true;
            h.fault.keep = pos;
        } else {
            h.corrupt.on = true;
            h.corrupt.pos = pos;
            h.corrupt.mask = mask;
        }
        return true;
    }
    case 2: return false;
    default: {
        /* At most 268 s a record, so that even a burst of them stays far from 2^32 us between two
         * polls (71 minutes: a main loop that never stalls that long need not fold more). */
        lp_host_clock_advance_us(in32(in) & 0x0FFFFFFFu);
        if (!in_burst) {
            deliver(); /* one poll, no bytes: the clock is read */
        }
        return true;
    }
    }
}

static void run(input *in)
{
    for (unsigned records = 0; in->n > 0 && records < MAX_RECORDS; records++) {
        uint8_t sel = in8(in);
        if (build_record(in, sel, false)) {
            if (h.sent_len > 0) {
                deliver();
            }
            continue;
        }
        /* A burst: several packets in the pipe before the bootloader runs (a nested burst
         * selector only counts as one of them). */
        unsigned count = (sel & 7u) + 2u;
        for (unsigned k = 0; k < count && in->n > 0; k++, records++) {
            (void)build_record(in, in8(in), true);
        }
        deliver();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size == 0) {
        return 0;
    }
    geometry_and_image_once();
    input in = {data, size};
    power_on(in8(&in));
    run(&in);
    REQUIRE(!h.ev.pending);
    return 0;
}

#endif
