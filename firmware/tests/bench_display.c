/* Display benchmark for one layout (built per shipped layout): the refresh rate the timing model
 * gives on an STM32F4 at 168 MHz (the SPI shift clock is what matters: SCK = APB2 84 MHz / 4 =
 * 21 MHz by default, i.e. 48 ns per bit rounded up), for every bit depth and after lowering, and
 * the frame conversion's cost on this host. Prints one JSON object. bench_display.py runs it under
 * callgrind (--mode submit / dither, toggling lp_display_submit / lp_display_poll) for instruction
 * counts per conversion.
 *   lp_bench_display_<layout> [--mode none|submit|dither] [--iterations N] [--sck-hz HZ] */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "lp_display.h"
#include "lp_display_map.h"
#include "lp_host_drive.h"
#include "lp_layout.h"
#include "lp_scan.h"

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e9 + ts.tv_nsec;
}

int main(int argc, char **argv)
{
    const char *mode = "none";
    long iterations = 200;
    unsigned long sck_hz = 21000000ul;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (strcmp(argv[i], "--mode") == 0) {
            mode = argv[i + 1];
        } else if (strcmp(argv[i], "--iterations") == 0) {
            iterations = strtol(argv[i + 1], NULL, 10);
        } else if (strcmp(argv[i], "--sck-hz") == 0) {
            sck_hz = strtoul(argv[i + 1], NULL, 10);
        } else {
            fprintf(stderr, "unknown option %s\n", argv[i]);
            return 2;
        }
    }
    const uint32_t ns_per_bit = (uint32_t)((1000000000ul + sck_hz - 1u) / sck_hz);
    lp_host_drive_reset(ns_per_bit);
    lp_display_init();

    static uint8_t frame[LP_CELLS_TOTAL * 3u];
    uint32_t x = 1;
    for (size_t i = 0; i < sizeof frame; i++) {
        x = x * 1664525u + 1013904223u;
        frame[i] = (uint8_t)(x >> 24);
    }
    double submit_ns = 0, dither_ns = 0;
    if (strcmp(mode, "none") == 0 || strcmp(mode, "submit") == 0) {
        const double t0 = now_ns();
        for (long i = 0; i < iterations; i++) {
            frame[0] = (uint8_t)i;
            lp_display_submit(frame, (uint16_t)i, 0);
        }
        submit_ns = (now_ns() - t0) / (double)iterations;
    }
    if (strcmp(mode, "none") == 0 || strcmp(mode, "dither") == 0) {
        lp_display_set_scan(0, true, 0, 0);
        lp_display_submit(frame, 0, 0);
        lp_display_poll(); /* settings re-conversion */
        const double t0 = now_ns();
        for (long i = 0; i < iterations; i++) {
            lp_host_drive_wait_idle();
            for (size_t s = 0; s < LP_DISPLAY_ROWS * (LP_BIT_DEPTH_DEFAULT + 1u); s++) {
                lp_host_drive_wait_idle();
                lp_display_scan_step(); /* a refresh: the engine takes the dithered buffer */
            }
            lp_display_poll();
        }
        dither_ns = (now_ns() - t0) / (double)iterations;
    }

    const lp_scan_timing t = {LP_DISPLAY_ROWS, LP_DISPLAY_ROW_BITS, ns_per_bit, LP_LSB_NS, LP_BLANK_NS};
    bool lowered12, lowered8;
    const unsigned fit12 = lp_scan_fit_depth(&t, 12, LP_SCAN_MIN_REFRESH_HZ, &lowered12);
    const unsigned fit8 = lp_scan_fit_depth(&t, 8, LP_SCAN_MIN_REFRESH_HZ, &lowered8);
    printf("{\"layout\": \"%s\", \"layout_id\": \"%08x\", \"cells\": %u, \"rows\": %u, \"row_bits\": %u, "
           "\"addressing\": \"%s\", \"cpu_hz\": 168000000, \"sck_hz\": %lu, \"shift_ns_per_bit\": %u, "
           "\"lsb_ns\": %u, \"blank_ns\": %u, \"min_refresh_hz\": %u, \"refresh_hz_x100_8bit\": %u, "
           "\"refresh_hz_x100_by_depth\": [",
           LP_LAYOUT_NAME, (unsigned)LP_LAYOUT_ID, (unsigned)LP_CELLS_TOTAL, (unsigned)LP_DISPLAY_ROWS,
           (unsigned)LP_DISPLAY_ROW_BITS, LP_MODULE_ADDRESSING_SELECT ? "select" : "chain", sck_hz, ns_per_bit,
           (unsigned)LP_LSB_NS, (unsigned)LP_BLANK_NS, (unsigned)LP_SCAN_MIN_REFRESH_HZ,
           lp_scan_refresh_hz_x100(&t, 8));
    for (unsigned d = 1; d <= 12u; d++) {
        printf("%s%u", d > 1 ? ", " : "", lp_scan_refresh_hz_x100(&t, d));
    }
    printf("], \"depth_for_8\": %u, \"depth_for_12\": %u, \"plane_buffer_bytes\": %u, \"iterations\": %ld, "
           "\"host_ns_per_submit\": %.0f, \"host_ns_per_dither_refresh\": %.0f}\n",
           fit8, fit12, (unsigned)(3u * LP_DISPLAY_PLANE_BYTES), iterations, submit_ns, dither_ns);
    return 0;
}
