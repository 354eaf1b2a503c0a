/* Area resampling of one RGB frame onto panel cells: decode + weighted accumulation in one pass.
 *
 * Loaded through ctypes by host/latpanel/resample/native.py; built by host/latpanel/resample/kernel.mk
 * (`make resample-lib` -> build/native/libresample.so). The operator is precomputed in Python:
 *
 *   runs   pixels a cell covers completely: (first pixel index, length, cell), one run per cell and row
 *   parts  pixels a cell covers partly: (pixel index, cell, covered area in source pixels)
 *
 * both sorted by pixel index, so a frame is read front to back once. Sums are per cell in double
 * (run sums in float, at most one image row long), then scaled by 1 / (the cell's whole polygon area)
 * — in contain mode the part of a cell outside the picture counts as black — and encoded to 8 bits:
 * linear light through a 4096-entry guess table and the exact code boundaries (nearest sRGB code),
 * gamma values by rounding to nearest. Single thread, no allocation: `acc` is the caller's scratch.
 */
#include <stddef.h>
#include <stdint.h>

#define ENC_BINS 4096

static inline uint8_t encode_linear(double v, const uint8_t *guess, const double *bound)
{
    if (!(v > 0.0)) /* also NaN */
        return 0;
    if (v >= 1.0)
        return 255;
    unsigned c = guess[(int)(v * ENC_BINS)];
    while (c < 255 && v >= bound[c]) /* bound[c]: lowest linear value whose nearest code is c + 1 */
        c++;
    while (c > 0 && v < bound[c - 1])
        c--;
    return (uint8_t)c;
}

static inline uint8_t round_gamma(double v)
{
    if (!(v > 0.0))
        return 0;
    if (v >= 255.0)
        return 255;
    /* round half to even, as numpy's rint */
    double f = (double)(int)v, d = v - f;
    int c = (int)f + (d > 0.5 || (d == 0.5 && ((int)f & 1)));
    return (uint8_t)c;
}

/* Linear light: pixels decoded through lut (256 floats, sRGB code -> linear light in [0, 1]).
 * guess: ENC_BINS + 1 entries, bound: 255 entries (see encode_linear). */
void lr_apply_linear(const uint8_t *img, const float *lut,
                     const int32_t *run_pix, const int32_t *run_len, const int32_t *run_cell, int64_t n_runs,
                     const int32_t *part_pix, const int32_t *part_cell, const float *part_w, int64_t n_parts,
                     const double *inv_area, int64_t n_cells, double *acc,
                     const uint8_t *guess, const double *bound, uint8_t *out)
{
    for (int64_t i = 0; i < 3 * n_cells; i++)
        acc[i] = 0.0;
    for (int64_t k = 0; k < n_runs; k++) {
        const uint8_t *p = img + 3 * (size_t)run_pix[k];
        int32_t n = run_len[k], j = 0;
        float r0 = 0, g0 = 0, b0 = 0, r1 = 0, g1 = 0, b1 = 0;
        for (; j + 1 < n; j += 2, p += 6) {
            r0 += lut[p[0]];
            g0 += lut[p[1]];
            b0 += lut[p[2]];
            r1 += lut[p[3]];
            g1 += lut[p[4]];
            b1 += lut[p[5]];
        }
        if (j < n) {
            r0 += lut[p[0]];
            g0 += lut[p[1]];
            b0 += lut[p[2]];
        }
        double *a = acc + 3 * (size_t)run_cell[k];
        a[0] += (double)(r0 + r1);
        a[1] += (double)(g0 + g1);
        a[2] += (double)(b0 + b1);
    }
    for (int64_t k = 0; k < n_parts; k++) {
        const uint8_t *p = img + 3 * (size_t)part_pix[k];
        float w = part_w[k];
        double *a = acc + 3 * (size_t)part_cell[k];
        a[0] += (double)(w * lut[p[0]]);
        a[1] += (double)(w * lut[p[1]]);
        a[2] += (double)(w * lut[p[2]]);
    }
    for (int64_t c = 0; c < n_cells; c++)
        for (int ch = 0; ch < 3; ch++)
            out[3 * c + ch] = encode_linear(acc[3 * c + ch] * inv_area[c], guess, bound);
}

/* Gamma space: the 8-bit values themselves are averaged (run sums exact in integers). */
void lr_apply_gamma(const uint8_t *img,
                    const int32_t *run_pix, const int32_t *run_len, const int32_t *run_cell, int64_t n_runs,
                    const int32_t *part_pix, const int32_t *part_cell, const float *part_w, int64_t n_parts,
                    const double *inv_area, int64_t n_cells, double *acc, uint8_t *out)
{
    for (int64_t i = 0; i < 3 * n_cells; i++)
        acc[i] = 0.0;
    for (int64_t k = 0; k < n_runs; k++) {
        const uint8_t *p = img + 3 * (size_t)run_pix[k];
        int32_t n = run_len[k];
        uint32_t r = 0, g = 0, b = 0;
        for (int32_t j = 0; j < n; j++, p += 3) {
            r += p[0];
            g += p[1];
            b += p[2];
        }
        double *a = acc + 3 * (size_t)run_cell[k];
        a[0] += (double)r;
        a[1] += (double)g;
        a[2] += (double)b;
    }
    for (int64_t k = 0; k < n_parts; k++) {
        const uint8_t *p = img + 3 * (size_t)part_pix[k];
        float w = part_w[k];
        double *a = acc + 3 * (size_t)part_cell[k];
        a[0] += (double)(w * (float)p[0]);
        a[1] += (double)(w * (float)p[1]);
        a[2] += (double)(w * (float)p[2]);
    }
    for (int64_t c = 0; c < n_cells; c++)
        for (int ch = 0; ch < 3; ch++)
            out[3 * c + ch] = round_gamma(acc[3 * c + ch] * inv_area[c]);
}

int lr_abi_version(void)
{
    return 3; /* 2: lr_coverage (coverage.c); 3: lr_scene_cells, lr_scene_points (scene_means.c) */
}
