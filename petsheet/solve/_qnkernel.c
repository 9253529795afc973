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
#include <string.h>

#define BLK 2048

/* Every exported pass is compiled twice, for AVX2 and for baseline x86-64, and the dynamic
 * loader picks the clone the machine can run (GCC's target_clones, an ifunc): with the rows
 * in cache (W = 100a on 2 ranks) the wider loads and additions make the passes about a third
 * faster, and at W = 300a, where memory bounds them, about a tenth.  flatten
 * inlines the dot products into each clone (called, they would run in their baseline form).
 * The clones give the same bits: no product is contracted into an FMA (-ffp-contract=off,
 * which GCC's -std=c99 implies but clang's does not; AVX2 alone has no FMA either), and the
 * vectorised loops keep the source's order of every sum (no -ffast-math), so iterates do not
 * depend on the machine.  tests/test_lbfgs.py compares the build against plain ones. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && defined(__GLIBC__) && \
    !defined(QN_NO_CLONES) /* (a plain build, the reference of tests/test_lbfgs.py) */
#define QN_PASS __attribute__((flatten, target_clones("avx2", "default")))
#else
#define QN_PASS
#endif

/* The interface of these functions, checked by lbfgs.py before it uses them: a library
 * built from an older source (an editable install not rebuilt) has other arguments, and
 * ctypes would call it without complaint. */
int64_t qn_interface(void) { return 5; }

/* Four doubles in one vector (GCC's and clang's vector extension): an operation on it is the
 * same operation on each lane, so a vector of partial sums is four scalar partial sums.
 * Loads are unaligned (memcpy); a float row's four entries are widened to double exactly
 * (element by element: __builtin_convertvector would need GCC 9). */
#if defined(__GNUC__) && !defined(__clang__)
/* The loads return 32-byte vectors: static, in one file, so no other code sees that ABI. */
#pragma GCC diagnostic ignored "-Wpsabi"
#endif
typedef double v4d __attribute__((vector_size(32)));
typedef float v4f __attribute__((vector_size(16)));
static inline v4d load_d(const double *p) { v4d v; memcpy(&v, p, sizeof v); return v; }
static inline v4d load_f(const float *p)
{
    v4f v;
    memcpy(&v, p, sizeof v);
    return (v4d){v[0], v[1], v[2], v[3]};
}

/* name(a, b, n) = a . b over n entries with four partial sums, lane j summing the entries
 * i = j mod 4 (independent chains that pipeline; the order is fixed, so the result is
 * reproducible), the tail added to lane 0, and the lanes summed as (0 + 1) + (2 + 3).  LA
 * and LB load four entries of a and b as doubles. */
#define DOT_DEF(name, TA, LA, TB, LB)                                                        \
    static double name(const TA *restrict a, const TB *restrict b, int64_t n)               \
    {                                                                                        \
        v4d p = {0.0, 0.0, 0.0, 0.0};                                                        \
        int64_t i = 0;                                                                       \
        for (; i + 4 <= n; i += 4) p += LA(a + i) * LB(b + i);                               \
        double p0 = p[0];                                                                    \
        for (; i < n; ++i) p0 += (double)a[i] * (double)b[i];                               \
        return (p0 + p[1]) + (p[2] + p[3]);                                                  \
    }

/* name(a, b, c, e, n, ab, ce) adds a . b to *ab and c . e to *ce in one loop, each summed
 * exactly as DOT_DEF sums it (the same bits), with both sets of partial sums in flight: a
 * lone dot product waits on its additions' latency, two at once hide it. */
#define DOT2_DEF(name, TA, LA, TB, LB, TC, LC, TE, LE)                                       \
    static void name(const TA *restrict a, const TB *restrict b, const TC *restrict c,      \
                     const TE *restrict e, int64_t n, double *ab, double *ce)               \
    {                                                                                        \
        v4d p = {0.0, 0.0, 0.0, 0.0}, q = {0.0, 0.0, 0.0, 0.0};                              \
        int64_t i = 0;                                                                       \
        for (; i + 4 <= n; i += 4) {                                                         \
            p += LA(a + i) * LB(b + i);                                                      \
            q += LC(c + i) * LE(e + i);                                                      \
        }                                                                                    \
        double p0 = p[0], q0 = q[0];                                                         \
        for (; i < n; ++i) {                                                                 \
            p0 += (double)a[i] * (double)b[i];                                               \
            q0 += (double)c[i] * (double)e[i];                                               \
        }                                                                                    \
        *ab += (p0 + p[1]) + (p[2] + p[3]);                                                  \
        *ce += (q0 + q[1]) + (q[2] + q[3]);                                                  \
    }

DOT_DEF(dot, double, load_d, double, load_d)
DOT2_DEF(dot2, double, load_d, double, load_d, double, load_d, double, load_d)

/* out[0] += g . d and out[1] += g . g in one pass (the line search's derivative along d and
 * the gradient's norm at the trial point). */
QN_PASS void qn_dots(int64_t n, const double *g, const double *d, double *out)
{
    for (int64_t i0 = 0; i0 < n; i0 += BLK) {
        int64_t nb = (i0 + BLK < n ? i0 + BLK : n) - i0;
        dot2(g + i0, d + i0, g + i0, g + i0, nb, out, out + 1);
    }
}

#define QN_T double
#define QN_LOAD load_d
#define QN(name) name##_d
#include "_qnpasses.h"
#undef QN_T
#undef QN_LOAD
#undef QN

#define QN_T float
#define QN_LOAD load_f
#define QN(name) name##_f
#include "_qnpasses.h"
#undef QN_T
#undef QN_LOAD
#undef QN
