/* The fused vector passes of petsheet's L-BFGS (petsheet/solve/lbfgs.py), loaded by ctypes.
 *
 * Each function makes one pass over the rank's entries, in blocks small enough that a block
 * of every stored row stays in cache while the several operations of the pass use it; the
 * numpy functions of lbfgs.py compute the same quantities (the reference they are tested
 * against).  Rows are the m1 = m + 1 slots of the row-major (m1, n) arrays S and Y.
 * Partial sums are accumulated per block in a fixed order, so results do not depend on
 * anything but n and the data.
 */
#include <math.h>
#include <stdint.h>

#define BLK 2048

/* The interface of these functions, checked by lbfgs.py before it uses them: a library
 * built from an older source (an editable install not rebuilt) has other arguments, and
 * ctypes would call it without complaint. */
int64_t qn_interface(void) { return 4; }

/* a . b over n entries with four partial sums (independent chains: the additions pipeline
 * and vectorise; the order is fixed, so the result is reproducible). */
static double dot(const double *restrict a, const double *restrict b, int64_t n)
{
    double p0 = 0.0, p1 = 0.0, p2 = 0.0, p3 = 0.0;
    int64_t i = 0;
    for (; i + 4 <= n; i += 4) {
        p0 += a[i] * b[i];
        p1 += a[i + 1] * b[i + 1];
        p2 += a[i + 2] * b[i + 2];
        p3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; ++i) p0 += a[i] * b[i];
    return (p0 + p1) + (p2 + p3);
}

/* s_p = x - s_p and y_p = g - y_p in place; out[2 m1] += y_p . y_p, out[2 m1 + 1] += s_p^2 . (1 / h)
 * (when h is given), and for each of the nrows slots r in rows: out[r] += S_r . g and
 * out[m1 + r] += S_r . y_p (a row that is about to be dropped is not read). */
void qn_pair(int64_t n, int64_t m1, const double *x, const double *g, double *S, double *Y,
             int64_t p, const double *h, double *out, const int64_t *rows, int64_t nrows)
{
    double *sp = S + p * n, *yp = Y + p * n;
    double w[BLK];
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t i1 = i0 + BLK < n ? i0 + BLK : n, nb = i1 - i0;
        for (int64_t i = i0; i < i1; ++i) {
            sp[i] = x[i] - sp[i];
            yp[i] = g[i] - yp[i];
        }
        out[2 * m1] += dot(yp + i0, yp + i0, nb);
        if (h) {
            for (int64_t i = 0; i < nb; ++i) w[i] = sp[i0 + i] / h[i0 + i];
            out[2 * m1 + 1] += dot(w, sp + i0, nb);
        }
        for (int64_t k = 0; k < nrows; ++k) {
            int64_t r = rows[k];
            const double *Sr = S + r * n + i0;
            out[r] += dot(Sr, g + i0, nb);
            out[m1 + r] += dot(Sr, yp + i0, nb);
        }
    }
}

/* The restricted-Broyden diagonal update in place: with D = 1 / (hs h),
 * h <- |1 / (D + a_y y^2 - a_s (D s)^2 - a_sy (D s) y)|; returns sum y^2 h (new h). */
double qn_diagonal(int64_t n, double *h, const double *s, const double *y, double hs,
                   double a_y, double a_s, double a_sy)
{
    double tot = 0.0, w[BLK];
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t i1 = i0 + BLK < n ? i0 + BLK : n, nb = i1 - i0;
        for (int64_t i = i0; i < i1; ++i) {
            double D = 1.0 / (hs * h[i]), Ds = D * s[i], yi = y[i];
            h[i] = fabs(1.0 / (D + a_y * yi * yi - a_s * Ds * Ds - a_sy * Ds * yi));
        }
        for (int64_t i = 0; i < nb; ++i) w[i] = y[i0 + i] * h[i0 + i];
        tot += dot(w, y + i0, nb);
    }
    return tot;
}

/* d = hs h (g - sum_r alpha_r Y_r) over the nrows slots r in rows; out[r] += Y_r . d for those,
 * out[m1] += g . d; and g copied into the free slot Y_q (q >= 0), the pass having g at hand. */
void qn_first(int64_t n, int64_t m1, const double *g, const double *Y, const double *alpha,
              const double *h, double hs, double *d, double *out, const int64_t *rows,
              int64_t nrows, double *Yq)
{
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t i1 = i0 + BLK < n ? i0 + BLK : n, nb = i1 - i0;
        for (int64_t i = i0; i < i1; ++i) d[i] = g[i];
        if (Yq)
            for (int64_t i = i0; i < i1; ++i) Yq[i] = g[i];
        for (int64_t k = 0; k < nrows; ++k) {
            const double *Yr = Y + rows[k] * n;
            double a = alpha[rows[k]];
            for (int64_t i = i0; i < i1; ++i) d[i] -= a * Yr[i];
        }
        for (int64_t i = i0; i < i1; ++i) d[i] *= hs * h[i];
        out[m1] += dot(g + i0, d + i0, nb);
        for (int64_t k = 0; k < nrows; ++k) out[rows[k]] += dot(Y + rows[k] * n + i0, d + i0, nb);
    }
}

/* d = -(d + sum_r c_r S_r) over the nrows slots r in rows; x copied into the free slot S_q;
 * and with trial != 0, the line search's first trial point x <- x + d in place (the pass has
 * x and d at hand: the step costs no pass of its own). */
void qn_second(int64_t n, const double *S, const double *c, double *d,
               const int64_t *rows, int64_t nrows, double *x, double *Sq, int64_t trial)
{
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t i1 = i0 + BLK < n ? i0 + BLK : n;
        for (int64_t k = 0; k < nrows; ++k) {
            const double *Sr = S + rows[k] * n;
            double a = c[rows[k]];
            for (int64_t i = i0; i < i1; ++i) d[i] += a * Sr[i];
        }
        for (int64_t i = i0; i < i1; ++i) d[i] = -d[i];
        if (Sq)
            for (int64_t i = i0; i < i1; ++i) Sq[i] = x[i];
        if (trial)
            for (int64_t i = i0; i < i1; ++i) x[i] += d[i];
    }
}

/* out[0] += g . d and out[1] += g . g in one pass (the line search's derivative along d and
 * the gradient's norm at the trial point). */
void qn_dots(int64_t n, const double *g, const double *d, double *out)
{
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t nb = (i0 + BLK < n ? i0 + BLK : n) - i0;
        out[0] += dot(g + i0, d + i0, nb);
        out[1] += dot(g + i0, g + i0, nb);
    }
}
