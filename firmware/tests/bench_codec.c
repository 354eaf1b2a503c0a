/* Codec throughput on the host: one frame of N RGB888 cells sent as FRAME_DATA packets of at
 * most max_payload = 1024 bytes ((1024 - 7) / 3 = 339 cells each) plus PRESENT.
 *
 *   lp_bench_codec [--cells N] [--iterations K]
 *
 * prints one JSON object: cells, max_payload, wire_bytes (one frame on the wire),
 * encode_bytes_per_s, decode_bytes_per_s, memcpy_bytes_per_s (wire bytes per second; memcpy of
 * wire_bytes bytes in the same run, as a reference for the machine). bench/protocol.py relies on
 * exactly this interface.
 *
 * Encode: frame CRC over the cell bytes, then each packet encoded straight from the cell buffer
 * (lp_msg_encode_packet). Decode: every wire byte through lp_decoder_push and each packet through
 * lp_msg_decode (the codec's work, as bench/protocol.py times the Python codec; assembling the
 * frame and checking its CRC is the application's, done once untimed to check the round trip).
 * Each figure is the best of 3 runs of K frames. Host-only (clock_gettime, stdio). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "lp_crc32.h"
#include "lp_decoder.h"
#include "lp_messages.h"
#include "lp_packet.h"

#define MAX_PAYLOAD 1024u
#define BYTES_PER_CELL 3u

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + (double)t.tv_nsec * 1e-9;
}

/* Encodes the frame; returns the wire length. */
static size_t cells_per_packet(void)
{
    return (MAX_PAYLOAD - (size_t)lp_msg_fixed_len(LP_TYPE_FRAME_DATA)) / BYTES_PER_CELL; /* 339 */
}

static size_t encode_frame(const uint8_t *cells, size_t count, uint8_t *wire, size_t cap)
{
    size_t per_packet = cells_per_packet();
    size_t len = 0;
    uint16_t seq = 0;
    for (size_t first = 0; first < count; first += per_packet) {
        size_t n = count - first < per_packet ? count - first : per_packet;
        lp_msg m = {.type = LP_TYPE_FRAME_DATA,
                    .frame_data = {.frame_id = 1, .format = LP_PIXEL_RGB888, .offset = (uint32_t)first,
                                   .data = cells + first * BYTES_PER_CELL, .data_len = n * BYTES_PER_CELL}};
        size_t w = lp_msg_encode_packet(&m, seq++, wire + len, cap - len);
        if (w == 0) {
            return 0;
        }
        len += w;
    }
    lp_msg present = {.type = LP_TYPE_PRESENT,
                      .present = {.frame_id = 1, .cells = (uint32_t)count,
                                  .frame_crc = lp_crc32_update(0, cells, count * BYTES_PER_CELL)}};
    size_t w = lp_msg_encode_packet(&present, seq, wire + len, cap - len);
    return w ? len + w : 0;
}

/* Decodes a frame's wire bytes. With a frame buffer, also assembles the cells and returns 1 when
 * PRESENT's CRC matches (0 otherwise); without, returns the number of messages decoded. */
static size_t decode_frame(lp_decoder *d, const uint8_t *wire, size_t len, uint8_t *frame, size_t count)
{
    size_t messages = 0, shown = 0;
    for (size_t i = 0; i < len; i++) {
        if (lp_decoder_push(d, wire[i]) != LP_DEC_PACKET) {
            continue;
        }
        const lp_packet *p = lp_decoder_packet(d);
        lp_msg m;
        if (lp_msg_decode(p->type, p->payload, p->payload_len, &m) != LP_OK) {
            return 0;
        }
        messages++;
        if (frame == NULL) {
            continue;
        }
        if (m.type == LP_TYPE_FRAME_DATA) {
            size_t at = (size_t)m.frame_data.offset * BYTES_PER_CELL;
            if (at + m.frame_data.data_len > count * BYTES_PER_CELL) {
                return 0;
            }
            memcpy(frame + at, m.frame_data.data, m.frame_data.data_len);
        } else if (m.type == LP_TYPE_PRESENT) {
            shown += m.present.cells == count &&
                     m.present.frame_crc == lp_crc32_update(0, frame, count * BYTES_PER_CELL);
        }
    }
    return frame != NULL ? shown : messages;
}

static void *(*volatile copy)(void *, const void *, size_t) = memcpy; /* not optimized away */

int main(int argc, char **argv)
{
    long cells = 1024, iterations = 1000;
    for (int i = 1; i < argc; i++) {
        if (i + 1 < argc && strcmp(argv[i], "--cells") == 0) {
            cells = strtol(argv[++i], NULL, 10);
        } else if (i + 1 < argc && strcmp(argv[i], "--iterations") == 0) {
            iterations = strtol(argv[++i], NULL, 10);
        } else {
            fprintf(stderr, "usage: %s [--cells N] [--iterations K]\n", argv[0]);
            return 2;
        }
    }
    if (cells < 1 || cells > 1000000 || iterations < 1) {
        fprintf(stderr, "need 1 <= cells <= 1000000 and iterations >= 1\n");
        return 2;
    }
    size_t count = (size_t)cells, bytes = count * BYTES_PER_CELL;
    size_t packets = count / cells_per_packet() + 2; /* FRAME_DATA packets and PRESENT */
    size_t cap = packets * lp_packet_wire_max(MAX_PAYLOAD);
    uint8_t *src = malloc(bytes), *frame = malloc(bytes), *wire = malloc(cap), *sink = malloc(cap);
    uint8_t *storage = malloc(LP_MAX_PACKET(MAX_PAYLOAD));
    if (!src || !frame || !wire || !sink || !storage) {
        fprintf(stderr, "out of memory\n");
        return 1;
    }
    uint32_t x = 0x12345678u; /* pseudo-random cells, zeros included, as real pixels have */
    for (size_t i = 0; i < bytes; i++) {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        src[i] = (uint8_t)x;
    }
    lp_decoder d;
    lp_decoder_init(&d, storage, LP_MAX_PACKET(MAX_PAYLOAD));

    /* Once for correctness: the frame must arrive intact. */
    size_t wire_bytes = encode_frame(src, count, wire, cap);
    if (wire_bytes == 0 || decode_frame(&d, wire, wire_bytes, frame, count) != 1 || memcmp(src, frame, bytes)) {
        fprintf(stderr, "codec round trip failed\n");
        return 1;
    }

    size_t messages = count / cells_per_packet() + (count % cells_per_packet() != 0) + 1;
    double t_encode = 1e30, t_decode = 1e30, t_copy = 1e30;
    int good = 1;
    for (int run = 0; run < 3; run++) {
        double t0 = now();
        size_t total = 0;
        for (long k = 0; k < iterations; k++) {
            total += encode_frame(src, count, wire, cap);
        }
        double t1 = now();
        size_t decoded = 0;
        for (long k = 0; k < iterations; k++) {
            decoded += decode_frame(&d, wire, wire_bytes, NULL, count);
        }
        double t2 = now();
        for (long k = 0; k < iterations; k++) {
            copy(sink, wire, wire_bytes);
        }
        double t3 = now();
        good &= total == wire_bytes * (size_t)iterations && decoded == messages * (size_t)iterations;
        t_encode = t1 - t0 < t_encode ? t1 - t0 : t_encode;
        t_decode = t2 - t1 < t_decode ? t2 - t1 : t_decode;
        t_copy = t3 - t2 < t_copy ? t3 - t2 : t_copy;
    }
    if (!good) {
        fprintf(stderr, "codec results changed between iterations\n");
        return 1;
    }
    double n = (double)wire_bytes * (double)iterations;
    printf("{\"cells\": %zu, \"max_payload\": %u, \"wire_bytes\": %zu, \"encode_bytes_per_s\": %.0f, "
           "\"decode_bytes_per_s\": %.0f, \"memcpy_bytes_per_s\": %.0f}\n",
           count, MAX_PAYLOAD, wire_bytes, n / (t_encode > 0 ? t_encode : 1e-9), n / (t_decode > 0 ? t_decode : 1e-9),
           n / (t_copy > 0 ? t_copy : 1e-9));
    free(storage);
    free(sink);
    free(wire);
    free(frame);
    free(src);
    return 0;
}
