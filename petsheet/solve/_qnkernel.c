/* The fused vector passes of petsheet's L-BFGS (petsheet/solve/lbfgs.py), loaded by ctypes.
 *
 * Each function makes one pass over the rank's entries, in blocks small enough that a block
 * of every stored row stays in cache while the several operations of the pass use it; the
 * numpy functions of lbfgs.py compute the same quantities (the reference they are tested
 * against).  Rows are the m1 = m + 1 slots of the row-major (m1, n) arrays S and Y, stored in
 * double (the functions ending _d) or single precision (_f, from _qnpasses.h included twice);
 * every product and sum is taken in double, with each stored entry as it was rounded, so the
 * recursion is exact for the stored pairs.  The previous iterate and gradient (xp, gp) are
 * double.  Partial sums are accumulated per block in a fixed order, so results do not depend
 * on anything but n and the data.
 */
#include <math.h>
#include <stdint.h>

#define BLK 2048

/* The interface of these functions, checked by lbfgs.py before it uses them: a library
 * built from an older source (an editable install not rebuilt) has other arguments, and
 * ctypes would call it without complaint. */
int64_t qn_interface(void) { return 5; }

/* a . b over n entries with four partial sums (independent chains: the additions pipeline
 * and vectorise; the order is fixed, so the result is reproducible). */
#define DOT_BODY                                                  \
    double p0 = 0.0, p1 = 0.0, p2 = 0.0, p3 = 0.0;                \
    int64_t i = 0;                                                \
    for (; i + 4 <= n; i += 4) {                                  \
        p0 += (double)a[i] * (double)b[i];                        \
        p1 += (double)a[i + 1] * (double)b[i + 1];                \
        p2 += (double)a[i + 2] * (double)b[i + 2];                \
        p3 += (double)a[i + 3] * (double)b[i + 3];                \
    }                                                             \
    for (; i < n; ++i) p0 += (double)a[i] * (double)b[i];         \
    return (p0 + p1) + (p2 + p3);

static double dot(const double *restrict a, const double *restrict b, int64_t n) { DOT_BODY }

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

#define QN_T double
#define QN(name) name##_d
#include "_qnpasses.h"
#undef QN_T
#undef QN

#define QN_T float
#define QN(name) name##_f
#include "_qnpasses.h"
#undef QN_T
#undef QN
