/* The passes of _qnkernel.c for stored rows of type QN_T (double or float), each function
 * named QN(name): included once per type. */

/* a . b, a a stored row and b double, or both stored rows; then two of them at once
 * (DOT2_DEF): r for a stored row, d for double. */
DOT_DEF(QN(dot_rd), QN_T, QN_LOAD, double, load_d)
DOT_DEF(QN(dot_rr), QN_T, QN_LOAD, QN_T, QN_LOAD)
DOT2_DEF(QN(dot2_rd_rr), QN_T, QN_LOAD, double, load_d, QN_T, QN_LOAD, QN_T, QN_LOAD)
DOT2_DEF(QN(dot2_rr_rd), QN_T, QN_LOAD, QN_T, QN_LOAD, QN_T, QN_LOAD, double, load_d)
DOT2_DEF(QN(dot2_rd_rd), QN_T, QN_LOAD, double, load_d, QN_T, QN_LOAD, double, load_d)
DOT2_DEF(QN(dot2_dd_rd), double, load_d, double, load_d, QN_T, QN_LOAD, double, load_d)

/* The new pair into slot p: s_p = x - xp, y_p = g - gp (rounded to QN_T); out[2 m1] +=
 * y_p . y_p, out[2 m1 + 1] += s_p^2 . (1 / h) (when h is given), and for each of the nrows
 * slots r in rows: out[r] += S_r . g and out[m1 + r] += S_r . y_p (a row that is about to be
 * dropped is not read). */
QN_PASS void QN(qn_pair)(int64_t n, int64_t m1, const double *x, const double *g, const double *xp,
                 const double *gp, QN_T *S, QN_T *Y, int64_t p, const double *h, double *out,
                 const int64_t *rows, int64_t nrows)
{
    QN_T *sp = S + p * n, *yp = Y + p * n;
    double w[BLK];
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t i1 = i0 + BLK < n ? i0 + BLK : n, nb = i1 - i0;
        for (int64_t i = i0; i < i1; ++i) {
            sp[i] = (QN_T)(x[i] - xp[i]);
            yp[i] = (QN_T)(g[i] - gp[i]);
        }
        if (h) {
            for (int64_t i = 0; i < nb; ++i) w[i] = (double)sp[i0 + i] / h[i0 + i];
            QN(dot2_rr_rd)(yp + i0, yp + i0, sp + i0, w, nb, out + 2 * m1, out + 2 * m1 + 1);
        } else {
            out[2 * m1] += QN(dot_rr)(yp + i0, yp + i0, nb);
        }
        for (int64_t k = 0; k < nrows; ++k) {
            int64_t r = rows[k];
            const QN_T *Sr = S + r * n + i0;
            QN(dot2_rd_rr)(Sr, g + i0, Sr, yp + i0, nb, out + r, out + m1 + r);
        }
    }
}

/* The restricted-Broyden diagonal update in place: with D = 1 / (hs h),
 * h <- |1 / (D + a_y y^2 - a_s (D s)^2 - a_sy (D s) y)|; returns sum y^2 h (new h). */
QN_PASS double QN(qn_diagonal)(int64_t n, double *h, const QN_T *s, const QN_T *y, double hs,
                       double a_y, double a_s, double a_sy)
{
    double tot = 0.0, w[BLK];
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t i1 = i0 + BLK < n ? i0 + BLK : n, nb = i1 - i0;
        for (int64_t i = i0; i < i1; ++i) {
            double D = 1.0 / (hs * h[i]), Ds = D * (double)s[i], yi = (double)y[i];
            h[i] = fabs(1.0 / (D + a_y * yi * yi - a_s * Ds * Ds - a_sy * Ds * yi));
        }
        for (int64_t i = 0; i < nb; ++i) w[i] = (double)y[i0 + i] * h[i0 + i];
        tot += QN(dot_rd)(y + i0, w, nb);
    }
    return tot;
}

/* d = hs h (g - sum_r alpha_r Y_r) over the nrows slots r in rows; out[r] += Y_r . d for those,
 * out[m1] += g . d; and g copied into gp (when given), the pass having g at hand. */
QN_PASS void QN(qn_first)(int64_t n, int64_t m1, const double *g, const QN_T *Y, const double *alpha,
                  const double *h, double hs, double *d, double *out, const int64_t *rows,
                  int64_t nrows, double *gp)
{
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t i1 = i0 + BLK < n ? i0 + BLK : n, nb = i1 - i0;
        for (int64_t i = i0; i < i1; ++i) d[i] = g[i];
        if (gp)
            for (int64_t i = i0; i < i1; ++i) gp[i] = g[i];
        for (int64_t k = 0; k < nrows; ++k) {
            const QN_T *Yr = Y + rows[k] * n;
            double a = alpha[rows[k]];
            for (int64_t i = i0; i < i1; ++i) d[i] -= a * (double)Yr[i];
        }
        for (int64_t i = i0; i < i1; ++i) d[i] *= hs * h[i];
        /* g . d beside the first row when the rows are odd in number, then the rows by two */
        int64_t k = 0;
        if (nrows > 0 && nrows % 2) {
            QN(dot2_dd_rd)(g + i0, d + i0, Y + rows[0] * n + i0, d + i0, nb, out + m1, out + rows[0]);
            k = 1;
        } else {
            out[m1] += dot(g + i0, d + i0, nb);
        }
        for (; k + 1 < nrows; k += 2)
            QN(dot2_rd_rd)(Y + rows[k] * n + i0, d + i0, Y + rows[k + 1] * n + i0, d + i0, nb, out + rows[k],
                           out + rows[k + 1]);
    }
}

/* d = -(d + sum_r c_r S_r) over the nrows slots r in rows; x copied into xp (when given); and
 * with trial != 0, the line search's first trial point x <- x + d in place (the pass has x and
 * d at hand: the step costs no pass of its own). */
QN_PASS void QN(qn_second)(int64_t n, const QN_T *S, const double *c, double *d, const int64_t *rows,
                   int64_t nrows, double *x, double *xp, int64_t trial)
{
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t i1 = i0 + BLK < n ? i0 + BLK : n;
        for (int64_t k = 0; k < nrows; ++k) {
            const QN_T *Sr = S + rows[k] * n;
            double a = c[rows[k]];
            for (int64_t i = i0; i < i1; ++i) d[i] += a * (double)Sr[i];
        }
        for (int64_t i = i0; i < i1; ++i) d[i] = -d[i];
        if (xp)
            for (int64_t i = i0; i < i1; ++i) xp[i] = x[i];
        if (trial)
            for (int64_t i = i0; i < i1; ++i) x[i] += d[i];
    }
}
