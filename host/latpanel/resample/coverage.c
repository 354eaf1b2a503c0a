/* The area of each convex cell polygon over each source pixel: the resampling operator, built in C.
 *
 * Loaded with kernel.c from build/native/libresample.so (native.py, kernel.mk). For every cell and
 * every pixel row its polygon crosses, the polygon is clipped to the row (Sutherland-Hodgman on two
 * half planes). Pixels whose four corners lie inside the polygon are covered completely (the polygon
 * is convex): they form one run per row, read off the polygon's extent at the row's two edges, and
 * are written as (cell, first pixel, length) with area exactly 1. The few pixels at the run's ends
 * are clipped once more to their column and their area taken by the shoelace formula relative to
 * the pixel's corner (accurate to ~1e-13 px). Output is cell by cell, pixels ascending (v * w + u);
 * coverage.coverage is the numpy reference the tests compare this with. A cell with a vertex
 * beyond +-1e9 px (or NaN) covers nothing.
 */
#include <math.h>
#include <stdint.h>

#define MAX_VERTS 64 /* native.py refuses polygons with more than MAX_VERTS - 8 vertices */
#define MIN_AREA 1e-12 /* shares below this (rounding noise of a zero) are dropped */

typedef struct {
    double x, y;
} pt;

/* Keep the part with coordinate `axis` <= bound (upper != 0) or >= bound (upper == 0). */
static int clip(const pt *in, int n, pt *out, int axis, double bound, int upper)
{
    int m = 0;
    for (int k = 0; k < n; k++) {
        pt p = in[k], q = in[(k + 1) % n];
        double cp = axis ? p.y : p.x, cq = axis ? q.y : q.x;
        double sp = upper ? cp - bound : bound - cp, sq = upper ? cq - bound : bound - cq;
        if (sp <= 0)
            out[m++] = p;
        if ((sp < 0 && sq > 0) || (sp > 0 && sq < 0)) {
            double t = sp / (sp - sq);
            pt r = {p.x + t * (q.x - p.x), p.y + t * (q.y - p.y)};
            if (axis)
                r.y = bound;
            else
                r.x = bound;
            out[m++] = r;
        }
    }
    return m;
}

static double area_about(const pt *p, int n, double cx, double cy)
{
    double s = 0;
    for (int k = 0; k < n; k++) {
        const pt *a = &p[k], *b = &p[(k + 1) % n];
        s += (a->x - cx) * (b->y - cy) - (b->x - cx) * (a->y - cy);
    }
    return 0.5 * s;
}

/* The polygon's extent [lo, hi] on the horizontal line at y; 0 when the line misses it. */
static int extent_at(const pt *p, int n, double y, double *lo, double *hi)
{
    int found = 0;
    for (int k = 0; k < n; k++) {
        pt a = p[k], b = p[(k + 1) % n];
        if ((a.y < y && b.y < y) || (a.y > y && b.y > y))
            continue;
        double x;
        if (a.y == b.y) { /* an edge on the line: both ends count */
            x = a.x < b.x ? a.x : b.x;
            double x2 = a.x < b.x ? b.x : a.x;
            if (!found || x < *lo)
                *lo = x;
            if (!found || x2 > *hi)
                *hi = x2;
            found = 1;
            continue;
        }
        x = a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y);
        if (!found || x < *lo)
            *lo = x;
        if (!found || x > *hi)
            *hi = x;
        found = 1;
    }
    return found;
}

/* Cells [first, n_cells) into the output arrays until one does not fit (its entries are then taken
 * back). xy: all vertices (u, v) in source pixels, cell c being xy[start[c]] .. xy[start[c + 1] - 1],
 * convex, either orientation. Returns the first cell not written (n_cells when all are); *n_runs and
 * *n_parts are the entries written. */
int64_t lr_coverage(const double *xy, const int64_t *start, int64_t first, int64_t n_cells,
                    int32_t width, int32_t height,
                    int32_t *run_cell, int32_t *run_pix, int32_t *run_len, int64_t cap_runs, int64_t *n_runs,
                    int32_t *part_cell, int32_t *part_pix, double *part_area, int64_t cap_parts,
                    int64_t *n_parts)
{
    int64_t nr = 0, np_ = 0;
    pt poly[MAX_VERTS], row[MAX_VERTS], col[MAX_VERTS], tmp[MAX_VERTS];
    for (int64_t c = first; c < n_cells; c++) {
        int64_t nr0 = nr, np0 = np_;
        int n = (int)(start[c + 1] - start[c]);
        if (n < 3 || n > MAX_VERTS - 8)
            continue;
        const double *v = xy + 2 * start[c];
        double minx = v[0], maxx = v[0], miny = v[1], maxy = v[1];
        for (int k = 1; k < n; k++) {
            minx = fmin(minx, v[2 * k]);
            maxx = fmax(maxx, v[2 * k]);
            miny = fmin(miny, v[2 * k + 1]);
            maxy = fmax(maxy, v[2 * k + 1]);
        }
        if (!(minx > -1e9 && maxx < 1e9 && miny > -1e9 && maxy < 1e9)) /* also NaN: no pixel */
            continue;
        /* local coordinates about the box's lower corner keep every difference accurate */
        double ox = floor(minx), oy = floor(miny);
        for (int k = 0; k < n; k++) {
            poly[k].x = v[2 * k] - ox;
            poly[k].y = v[2 * k + 1] - oy;
        }
        if (area_about(poly, n, 0, 0) < 0)
            for (int k = 0; k < n / 2; k++) {
                pt t = poly[k];
                poly[k] = poly[n - 1 - k];
                poly[n - 1 - k] = t;
            }
        double top = fmax(maxy - oy, 0);
        int64_t j0 = (int64_t)oy > 0 ? (int64_t)oy : 0;
        int64_t j1 = (int64_t)oy + (int64_t)ceil(top);
        if (j1 > height)
            j1 = height;
        int fits = 1;
        for (int64_t j = j0; j < j1 && fits; j++) {
            double y0 = (double)(j - (int64_t)oy), y1 = y0 + 1;
            int m = clip(poly, n, tmp, 1, y0, 0);
            m = clip(tmp, m, row, 1, y1, 1);
            if (m < 3)
                continue;
            double rminx = row[0].x, rmaxx = row[0].x;
            for (int k = 1; k < m; k++) {
                rminx = fmin(rminx, row[k].x);
                rmaxx = fmax(rmaxx, row[k].x);
            }
            int64_t i0 = (int64_t)floor(rminx) + (int64_t)ox, i1 = (int64_t)ceil(rmaxx) + (int64_t)ox;
            if (i0 < 0)
                i0 = 0;
            if (i1 > width)
                i1 = width;
            /* full pixels: every corner inside, i.e. within the polygon's extent on both row edges */
            int64_t f0 = i1, f1 = i1;
            double lo0, hi0, lo1, hi1;
            if (extent_at(poly, n, y0, &lo0, &hi0) && extent_at(poly, n, y1, &lo1, &hi1)) {
                int64_t a = (int64_t)ceil(fmax(lo0, lo1)) + (int64_t)ox;
                int64_t b = (int64_t)floor(fmin(hi0, hi1)) + (int64_t)ox; /* pixels a .. b - 1 */
                if (a < i0)
                    a = i0;
                if (b > i1)
                    b = i1;
                if (a < b) {
                    f0 = a;
                    f1 = b;
                }
            }
            for (int64_t i = i0; i < i1; i++) {
                if (i == f0) {
                    if (nr >= cap_runs) {
                        fits = 0;
                        break;
                    }
                    run_cell[nr] = (int32_t)c;
                    run_pix[nr] = (int32_t)(j * width + f0);
                    run_len[nr] = (int32_t)(f1 - f0);
                    nr++;
                    i = f1 - 1;
                    continue;
                }
                double x0 = (double)(i - (int64_t)ox);
                int mc = clip(row, m, tmp, 0, x0, 0);
                mc = clip(tmp, mc, col, 0, x0 + 1, 1);
                if (mc < 3)
                    continue;
                double a = area_about(col, mc, x0, y0);
                if (!(a > MIN_AREA))
                    continue;
                if (np_ >= cap_parts) {
                    fits = 0;
                    break;
                }
                part_cell[np_] = (int32_t)c;
                part_pix[np_] = (int32_t)(j * width + i);
                part_area[np_] = a;
                np_++;
            }
        }
        if (!fits) {
            *n_runs = nr0;
            *n_parts = np0;
            return c;
        }
    }
    *n_runs = nr;
    *n_parts = np_;
    return n_cells;
}
