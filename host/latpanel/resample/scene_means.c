/* The analytic scenes of latpanel.paper averaged in linear light over each cell's samples.
 *
 * Loaded through ctypes by host/latpanel/paper/cell_sampling.py (via resample/native.py, whose
 * library this file is part of). numpy needs a dozen passes over every sample (position, phase,
 * sine, sRGB decode, weighted sum); here each sample is one pass, which is what lets a pattern source
 * build in milliseconds. The numpy evaluation in cell_sampling.CellSamples.means stays as the
 * reference this is tested against.
 *
 * A scene maps panel millimetres (origin bottom-left, y up) to linear light:
 *   LR_ZONE_PLATE    the paper's Z2 on the unit square fitted into the panel, black beside it;
 *                    param: the affine panel mm -> (u, v) (6 values, v down), then the table step
 *                    (entries per radian); lut (LR_LUT_N + 1 values): decode(Z2) against the phase
 *                    1600 (u^2 + (1 - v)^2) over one period, read with linear interpolation.
 *   LR_CHECKERBOARD  the checker plane through the camera of scenes.Camera, the panel its screen;
 *                    param: the ray's affine coefficients gx[3], gy[3], g0[3], then eye height,
 *                    eye x, eye z, panel height mm, and the linear light of LIGHT, DARK and SKY.
 * The formulas follow scenes.py operation for operation, so where a sample's value has no table
 * (the checkerboard) it is the numpy one.
 *
 * Single thread, no allocation; the caller's sum / wsum are accumulated into, not cleared.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define LR_ZONE_PLATE 0
#define LR_CHECKERBOARD 1
#define LR_LUT_N 4096 /* table entries per period: interpolation error below 1e-6 of full scale */

static inline double zone_plate(const double *p, const double *lut, double x, double y)
{
    double u = p[0] * x + p[1] * y + p[2];
    double w = 1.0 - (p[3] * x + p[4] * y + p[5]); /* y up, half-open like the panel's [0, Y) */
    if (!(u >= 0.0 && u < 1.0 && w >= 0.0 && w < 1.0))
        return 0.0;
    double t = 1600.0 * (u * u + w * w) * p[6]; /* >= 0: the phase in table steps */
    int64_t i = (int64_t)t;
    double f = t - (double)i;
    const double *e = lut + (i & (LR_LUT_N - 1));
    return e[0] + f * (e[1] - e[0]);
}

/* floor(v) without a libm call: |v| >= 2^52 is an integer already (and NaN stays NaN) */
static inline double floor_fast(double v)
{
    if (!(fabs(v) < 4503599627370496.0))
        return v;
    double t = (double)(int64_t)v;
    return t - (double)(t > v);
}

static inline double checkerboard(const double *p, double x, double y)
{
    double sx = x, sy = p[12] - y; /* screen y runs down from the panel's top */
    double d0 = sx * p[0] + sy * p[3] + p[6];
    double d1 = sx * p[1] + sy * p[4] + p[7];
    double d2 = sx * p[2] + sy * p[5] + p[8];
    if (!(d1 < 0.0))
        return p[15]; /* the ray does not go down: sky */
    double t = p[9] / -d1;
    double s = floor_fast(p[10] + t * d0) + floor_fast(p[11] + t * d2);
    /* numpy's (s % 2.0) == 0: s is an integer; beyond 2^53 every double is even; inf and NaN
     * give NaN there, which is not 0 */
    int even = fabs(s) < 9007199254740992.0 ? !((int64_t)s & 1) : isfinite(s);
    return even ? p[13] : p[14];
}

/* One cell's sum over centre + offsets; kind is a constant where this is inlined, so each scene
 * gets its own loop. Two accumulators halve the chain of dependent additions. */
static inline void cell_sum(int32_t kind, const double *p, const double *lut, double cx, double cy,
                            const double *offsets, const double *weights, int64_t m,
                            const uint8_t *keep, double *sum, double *wsum)
{
    double s0 = 0.0, s1 = 0.0, w0 = 0.0, w1 = 0.0;
    int64_t k = 0;
    if (!keep) {
        for (; k + 1 < m; k += 2) {
            double a = kind == LR_ZONE_PLATE
                ? zone_plate(p, lut, cx + offsets[2 * k], cy + offsets[2 * k + 1])
                : checkerboard(p, cx + offsets[2 * k], cy + offsets[2 * k + 1]);
            double b = kind == LR_ZONE_PLATE
                ? zone_plate(p, lut, cx + offsets[2 * k + 2], cy + offsets[2 * k + 3])
                : checkerboard(p, cx + offsets[2 * k + 2], cy + offsets[2 * k + 3]);
            s0 += weights[k] * a;
            s1 += weights[k + 1] * b;
            w0 += weights[k];
            w1 += weights[k + 1];
        }
    }
    for (; k < m; k++) {
        if (keep && !keep[k])
            continue;
        double x = cx + offsets[2 * k], y = cy + offsets[2 * k + 1];
        s0 += weights[k] * (kind == LR_ZONE_PLATE ? zone_plate(p, lut, x, y) : checkerboard(p, x, y));
        w0 += weights[k];
    }
    *sum += s0 + s1;
    *wsum += w0 + w1;
}

/* Cells sampled at their centre plus every offset of Q: for j < n, cell = cells[j] gets
 * sum += sum_m w_m f(centre + offset_m) and wsum += sum_m w_m, over the offsets whose mask byte
 * (mask + j * m, when mask is not NULL) is nonzero. */
void lr_scene_cells(int32_t kind, const double *param, const double *lut, const double *centres,
                    const int32_t *cells, int64_t n, const double *offsets, const double *weights,
                    int64_t m, const uint8_t *mask, double *sum, double *wsum)
{
    for (int64_t j = 0; j < n; j++) {
        int32_t c = cells[j];
        double cx = centres[2 * (size_t)c], cy = centres[2 * (size_t)c + 1];
        const uint8_t *keep = mask ? mask + (size_t)j * (size_t)m : NULL;
        if (kind == LR_ZONE_PLATE)
            cell_sum(LR_ZONE_PLATE, param, lut, cx, cy, offsets, weights, m, keep, sum + c, wsum + c);
        else
            cell_sum(LR_CHECKERBOARD, param, lut, cx, cy, offsets, weights, m, keep, sum + c, wsum + c);
    }
}

/* Samples listed one by one: sample k (at xy[2k], xy[2k + 1], weight w[k]) belongs to cell[k]. */
void lr_scene_points(int32_t kind, const double *param, const double *lut, const double *xy,
                     const double *w, const int32_t *cell, int64_t n, double *sum, double *wsum)
{
    for (int64_t k = 0; k < n; k++) {
        double x = xy[2 * (size_t)k], y = xy[2 * (size_t)k + 1];
        sum[cell[k]] += w[k] * (kind == LR_ZONE_PLATE ? zone_plate(param, lut, x, y) : checkerboard(param, x, y));
        wsum[cell[k]] += w[k];
    }
}
