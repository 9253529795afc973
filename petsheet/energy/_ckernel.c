/* Compiled energy kernel of petsheet: strain and bending energies with their
 * exact gradients, and the chart map, over a rank's local elements.
 *
 *   E_strain = k/2 sum_bonds (|x_b - x_a| - l_ab)^2
 *   E_bend   = kappa/2 sum_hinges |n_a - n_b|^2,  n = (e1 x e2)/|e1 x e2|
 *   E_sub    = K/2 sum_vertices h^2
 *
 * Gradients are ADDED into g (n_local x 3, row-major).  The numpy code in
 * petsheet/energy.py is the reference these loops are tested against.
 * Loaded with ctypes; the Python module stub only makes it importable. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

typedef int32_t idx_t;

/* One bond: adds its gradient into g, returns (l - l0)^2. */
static inline double strain_one(int64_t e, const idx_t *restrict bonds, const double *restrict rest,
                                double k, const double *restrict x, double *restrict g)
{
    const idx_t a = bonds[2 * e], b = bonds[2 * e + 1];
    const double dx = x[3 * b] - x[3 * a];
    const double dy = x[3 * b + 1] - x[3 * a + 1];
    const double dz = x[3 * b + 2] - x[3 * a + 2];
    const double l = sqrt(dx * dx + dy * dy + dz * dz);
    const double s = l - rest[e];
    const double f = k * s / l;
    g[3 * b] += f * dx;     g[3 * b + 1] += f * dy;     g[3 * b + 2] += f * dz;
    g[3 * a] -= f * dx;     g[3 * a + 1] -= f * dy;     g[3 * a + 2] -= f * dz;
    return s * s;
}

/* Consecutive elements share vertices, so one sweep waits on its own read-modify-writes
 * of g (and on one running sum).  Two interleaved sweeps, half the list apart, are two
 * independent chains that the CPU overlaps. */
double ps_strain(int64_t nb, const idx_t *restrict bonds, const double *restrict rest, double k,
                 const double *restrict x, double *restrict g)
{
    const int64_t h = nb / 2;
    double E0 = 0.0, E1 = 0.0;
    for (int64_t e = 0; e < h; ++e) {
        E0 += strain_one(e, bonds, rest, k, x, g);
        E1 += strain_one(e + h, bonds, rest, k, x, g);
    }
    if (nb & 1) E0 += strain_one(nb - 1, bonds, rest, k, x, g);
    return 0.5 * k * (E0 + E1);
}

/* Triangle normals n (nt x 3) and inverse doubled areas 1/|N|.  Returns the number of triangles
 * that are degenerate (zero area) or inverted: whose normal points into the sphere,
 * N . (p0/R + z) <= 0 with positions p from the pole (inv_R = 0 when flat). */
static inline int normal_one(int64_t t, const idx_t *restrict tri, const double *restrict x,
                             double *restrict n, double *restrict area2, double inv_R)
{
    const double *p0 = x + 3 * tri[3 * t], *p1 = x + 3 * tri[3 * t + 1], *p2 = x + 3 * tri[3 * t + 2];
    const double a0 = p1[0] - p0[0], a1 = p1[1] - p0[1], a2 = p1[2] - p0[2];
    const double b0 = p2[0] - p0[0], b1 = p2[1] - p0[1], b2 = p2[2] - p0[2];
    const double N0 = a1 * b2 - a2 * b1, N1 = a2 * b0 - a0 * b2, N2 = a0 * b1 - a1 * b0;
    const double A = sqrt(N0 * N0 + N1 * N1 + N2 * N2);
    const double inv = 1.0 / A;
    n[3 * t] = N0 * inv; n[3 * t + 1] = N1 * inv; n[3 * t + 2] = N2 * inv;
    area2[t] = inv; /* the inverse doubled area: the back-propagation multiplies by it */
    return !(A > 0.0) || !(N0 * p0[0] * inv_R + N1 * p0[1] * inv_R + N2 * (1.0 + p0[2] * inv_R) > 0.0);
}

static int64_t normals(int64_t nt, const idx_t *restrict tri, const double *restrict x, double *restrict n,
                       double *restrict area2, double inv_R)
{
    int64_t bad = 0;
    for (int64_t t = 0; t < nt; ++t) bad += normal_one(t, tri, x, n, area2, inv_R);
    return bad;
}

/* Back-propagate w = dE/dn of triangle tv (normal nn, inverse doubled area inv) into g:
 * through n = N/|N| (the projector), then N = e1 x e2. */
static inline void normal_backprop(const idx_t *restrict tv, const double *restrict x, const double *restrict nn,
                                   double inv, double g0, double g1, double g2, double *restrict g)
{
    const idx_t i0 = tv[0], i1 = tv[1], i2 = tv[2];
    const double *p0 = x + 3 * i0, *p1 = x + 3 * i1, *p2 = x + 3 * i2;
    const double a0 = p1[0] - p0[0], a1 = p1[1] - p0[1], a2 = p1[2] - p0[2];
    const double b0 = p2[0] - p0[0], b1 = p2[1] - p0[1], b2 = p2[2] - p0[2];
    const double ng = nn[0] * g0 + nn[1] * g1 + nn[2] * g2;
    /* gradient with respect to N = e1 x e2, through n = N/|N| */
    const double G0 = (g0 - nn[0] * ng) * inv, G1 = (g1 - nn[1] * ng) * inv, G2 = (g2 - nn[2] * ng) * inv;
    /* g_e1 = e2 x G, g_e2 = G x e1 */
    const double u0 = b1 * G2 - b2 * G1, u1 = b2 * G0 - b0 * G2, u2 = b0 * G1 - b1 * G0;
    const double v0 = G1 * a2 - G2 * a1, v1 = G2 * a0 - G0 * a2, v2 = G0 * a1 - G1 * a0;
    g[3 * i1] += u0; g[3 * i1 + 1] += u1; g[3 * i1 + 2] += u2;
    g[3 * i2] += v0; g[3 * i2 + 1] += v1; g[3 * i2 + 2] += v2;
    g[3 * i0] -= u0 + v0; g[3 * i0 + 1] -= u1 + v1; g[3 * i0 + 2] -= u2 + v2;
}

/* One owned triangle t: back-propagates dE/dn_t into g, returns sum_s |n_t - n_s|^2. */
static inline double bend_one(int64_t t, const idx_t *restrict tri, const idx_t *restrict nbr, double kappa,
                              const double *restrict x, const double *restrict n,
                              const double *restrict area2, double *restrict g)
{
    const double *nn = n + 3 * t;
    double g0 = 0.0, g1 = 0.0, g2 = 0.0, E = 0.0;
    for (int k = 0; k < 3; ++k) {
        const idx_t s = nbr[3 * t + k];
        if (s < 0) continue;
        const double d0 = nn[0] - n[3 * s], d1 = nn[1] - n[3 * s + 1], d2 = nn[2] - n[3 * s + 2];
        E += d0 * d0 + d1 * d1 + d2 * d2;
        g0 += d0; g1 += d1; g2 += d2;
    }
    normal_backprop(tri + 3 * t, x, nn, area2[t], kappa * g0, kappa * g1, kappa * g2, g);
    return E;
}

/* Triangle-wise bending.  Each owned triangle t carries half of each of its hinges,
 *   E_t = kappa/4 sum_{s in nbr(t)} |n_t - n_s|^2,  dE/dn_t = kappa sum_s (n_t - n_s),
 * which is the whole of dE/dn_t: so its gradient is back-propagated at once, with no
 * per-triangle gradient array (half the memory traffic of a hinge loop).  Normals of
 * all local triangles (owned, then ghosts) are computed first; the owned triangles are
 * then swept as two interleaved halves (see ps_strain).
 * nbr: nt_owned x 3, -1 where the edge is on the boundary. */
double ps_bend(int64_t nt, const idx_t *restrict tri, int64_t nt_owned, const idx_t *restrict nbr, double kappa,
               const double *restrict x, double *restrict n, double *restrict area2, double *restrict g,
               double inv_R, int64_t *bad)
{
    *bad = normals(nt, tri, x, n, area2, inv_R);
    if (*bad) return INFINITY; /* a domain error: the line search backs off */
    const int64_t h = nt_owned / 2;
    double E0 = 0.0, E1 = 0.0;
    for (int64_t t = 0; t < h; ++t) {
        E0 += bend_one(t, tri, nbr, kappa, x, n, area2, g);
        E1 += bend_one(t + h, tri, nbr, kappa, x, n, area2, g);
    }
    if (nt_owned & 1) E0 += bend_one(nt_owned - 1, tri, nbr, kappa, x, n, area2, g);
    return 0.25 * kappa * (E0 + E1);
}

/* ---- Bending with rest dihedral angles (a curved target; petsheet/energy/terms.py states
 * the form): per hinge kappa [1 - c0 n_a.n_b - s0 e.(n_a x n_b)], evaluated as
 * kappa/2 |n_a - m_b|^2 with m_b = c0 n_b + s0 n_b x e, e the shared edge in a's
 * counter-clockwise order (the same angle from either side). */

/* One owned triangle t carrying half of each of its hinges: returns sum_s |n_t - m_s|^2, adds
 * the whole of dE/dn_t back-propagated through n_t, and half of each hinge's edge term. */
static inline double bend_rest_one(int64_t t, const idx_t *restrict tri, const idx_t *restrict nbr,
                                   const double *restrict c0, const double *restrict s0, double kappa,
                                   const double *restrict x, const double *restrict n,
                                   const double *restrict area2, double *restrict g)
{
    const double *nn = n + 3 * t;
    const idx_t *tv = tri + 3 * t;
    double g0 = 0.0, g1 = 0.0, g2 = 0.0, E = 0.0;
    for (int k = 0; k < 3; ++k) {
        const idx_t s = nbr[3 * t + k];
        if (s < 0) continue;
        const idx_t *sv = tri + 3 * s;
        int i = 0; /* the edge (tv[i], tv[i+1]) that s shares */
        for (int c = 0; c < 3; ++c) {
            const idx_t p = tv[c], q = tv[(c + 1) % 3];
            const int hp = (p == sv[0]) | (p == sv[1]) | (p == sv[2]);
            const int hq = (q == sv[0]) | (q == sv[1]) | (q == sv[2]);
            if (hp && hq) { i = c; break; }
        }
        const idx_t p = tv[i], q = tv[(i + 1) % 3];
        const double d0 = x[3 * q] - x[3 * p], d1 = x[3 * q + 1] - x[3 * p + 1], d2 = x[3 * q + 2] - x[3 * p + 2];
        const double L = sqrt(d0 * d0 + d1 * d1 + d2 * d2), iL = 1.0 / L;
        const double e0 = d0 * iL, e1 = d1 * iL, e2 = d2 * iL;
        const double *ns = n + 3 * s;
        const double c = c0[3 * t + k], sn = s0[3 * t + k];
        /* m = c n_s + sn (n_s x e) */
        const double m0 = c * ns[0] + sn * (ns[1] * e2 - ns[2] * e1);
        const double m1 = c * ns[1] + sn * (ns[2] * e0 - ns[0] * e2);
        const double m2 = c * ns[2] + sn * (ns[0] * e1 - ns[1] * e0);
        const double D0 = nn[0] - m0, D1 = nn[1] - m1, D2 = nn[2] - m2;
        E += D0 * D0 + D1 * D1 + D2 * D2;
        g0 -= m0; g1 -= m1; g2 -= m2;
        /* half the edge term: w = -kappa/2 s0 (n_t x n_s), through e = d/|d| */
        const double hw = -0.5 * kappa * sn;
        const double w0 = hw * (nn[1] * ns[2] - nn[2] * ns[1]);
        const double w1 = hw * (nn[2] * ns[0] - nn[0] * ns[2]);
        const double w2 = hw * (nn[0] * ns[1] - nn[1] * ns[0]);
        const double ew = e0 * w0 + e1 * w1 + e2 * w2;
        const double f0 = (w0 - e0 * ew) * iL, f1 = (w1 - e1 * ew) * iL, f2 = (w2 - e2 * ew) * iL;
        g[3 * q] += f0; g[3 * q + 1] += f1; g[3 * q + 2] += f2;
        g[3 * p] -= f0; g[3 * p + 1] -= f1; g[3 * p + 2] -= f2;
    }
    normal_backprop(tv, x, nn, area2[t], kappa * g0, kappa * g1, kappa * g2, g);
    return E;
}

/* Triangle-wise bending with rest angles: as ps_bend, with c0, s0 (nt_owned x 3) the cosine and
 * sine of the rest angle of each neighbour slot.  The gradient with respect to n_t of the
 * hinge (t, s) is -kappa m_s whichever side holds it, so each triangle back-propagates its own. */
double ps_bend_rest(int64_t nt, const idx_t *restrict tri, int64_t nt_owned, const idx_t *restrict nbr,
                    const double *restrict c0, const double *restrict s0, double kappa,
                    const double *restrict x, double *restrict n, double *restrict area2, double *restrict g,
                    double inv_R, int64_t *bad)
{
    *bad = normals(nt, tri, x, n, area2, inv_R);
    if (*bad) return INFINITY;
    double E = 0.0;
    for (int64_t t = 0; t < nt_owned; ++t) E += bend_rest_one(t, tri, nbr, c0, s0, kappa, x, n, area2, g);
    return 0.25 * kappa * E;
}

/* Degenerate or inverted triangles among tri (for scenes without bending). */
int64_t ps_count_bad(int64_t nt, const idx_t *restrict tri, const double *restrict x, double *restrict n, double *restrict area2, double inv_R)
{
    return normals(nt, tri, x, n, area2, inv_R);
}

/* Chart of petsheet/chart.py: q = (u, v, h) -> x measured from the pole.
 * g (may be NULL) is zeroed on the way: the gradient accumulator of the same vertices.
 * inv_s (may be NULL) keeps 1/s per vertex for the pullback of the same q.
 * One division serves 1/s and 1/(R + s): both come from 1/(s (R + s)). */
void ps_chart_map(int64_t n, double R, const double *restrict q, double *restrict x, double *restrict g, double *restrict inv_s)
{
    for (int64_t i = 0; i < n; ++i) {
        if (g) { g[3 * i] = 0.0; g[3 * i + 1] = 0.0; g[3 * i + 2] = 0.0; }
        const double u = q[3 * i], v = q[3 * i + 1], h = q[3 * i + 2];
        const double w = u * u + v * v, s = sqrt(w + R * R), d = 1.0 / (s * (R + s));
        const double is = (R + s) * d, f = (R + h) * is;
        x[3 * i] = f * u;
        x[3 * i + 1] = f * v;
        x[3 * i + 2] = R * (h * is - w * d);
        if (inv_s) inv_s[i] = is;
    }
}

/* Pull the Cartesian gradient back to q, in place; with K > 0 also add the Winkler
 * term K/2 h^2 (returned), fused into the same pass over the owned vertices.
 * inv_s: 1/s from ps_chart_map at the same q, or NULL to compute it. */
double ps_chart_pullback(int64_t n, double R, const double *restrict q, double *restrict g, double K, const double *restrict inv_s)
{
    double E = 0.0;
    for (int64_t i = 0; i < n; ++i) {
        const double u = q[3 * i], v = q[3 * i + 1], h = q[3 * i + 2];
        const double is = inv_s ? inv_s[i] : 1.0 / sqrt(u * u + v * v + R * R), f = (R + h) * is;
        double *gi = g + 3 * i;
        const double ng = (u * gi[0] + v * gi[1] + R * gi[2]) * is, nis = ng * is;
        gi[0] = f * (gi[0] - nis * u);
        gi[1] = f * (gi[1] - nis * v);
        gi[2] = ng + K * h;
        E += h * h;
    }
    return 0.5 * K * E;
}

/* ---- The quadric chart (petsheet/discretize/chart.py, QuadricChart, states the equations):
 * x = S(u, v) + h n(u, v), S = (u, v, (a u^2 + b v^2)/2), n = N phi, N = (-a u, -b v, 1),
 * phi = 1/|N|; a = 1/R1, b = 1/R2.  g (may be NULL) is zeroed on the way; inv_w (may be
 * NULL) keeps phi per vertex for the pullback of the same q. */
void ps_quadric_map(int64_t n, double a, double b, const double *restrict q, double *restrict x,
                    double *restrict g, double *restrict inv_w)
{
    for (int64_t i = 0; i < n; ++i) {
        if (g) { g[3 * i] = 0.0; g[3 * i + 1] = 0.0; g[3 * i + 2] = 0.0; }
        const double u = q[3 * i], v = q[3 * i + 1], h = q[3 * i + 2];
        const double au = a * u, bv = b * v, phi = 1.0 / sqrt(1.0 + au * au + bv * bv), hp = h * phi;
        x[3 * i] = u - hp * au;
        x[3 * i + 1] = v - hp * bv;
        x[3 * i + 2] = 0.5 * (au * u + bv * v) + hp;
        if (inv_w) inv_w[i] = phi;
    }
}

/* g_q = J^T g in place (J = dx/dq of the quadric chart); with K > 0 the Winkler term
 * K/2 h^2 (returned) in the same pass.  inv_w: phi from ps_quadric_map at the same q, or NULL. */
double ps_quadric_pullback(int64_t n, double a, double b, const double *restrict q, double *restrict g,
                           double K, const double *restrict inv_w)
{
    double E = 0.0;
    for (int64_t i = 0; i < n; ++i) {
        const double u = q[3 * i], v = q[3 * i + 1], h = q[3 * i + 2];
        const double au = a * u, bv = b * v;
        const double phi = inv_w ? inv_w[i] : 1.0 / sqrt(1.0 + au * au + bv * bv), hp = h * phi;
        double *gi = g + 3 * i;
        const double gx = gi[0], gy = gi[1], gz = gi[2];
        const double gh = phi * (gz - au * gx - bv * gy), pgh = phi * gh;
        gi[0] = gx + au * gz - hp * a * (gx + au * pgh);
        gi[1] = gy + bv * gz - hp * b * (gy + bv * pgh);
        gi[2] = gh + K * h;
        E += h * h;
    }
    return 0.5 * K * E;
}

/* ---- The exact Hessian (petsheet/hessian.py states the equations; its numpy code
 * is the reference these loops are tested against). Cartesian 3x3 blocks are ADDED
 * into pair slots: element block (a, b) of bond e goes to Hx[9 * pb[4e + 2a + b]],
 * of hinge h (vertices: alpha's three, then beta's apex) to Hx[9 * ph[16h + 4a + b]].
 * gauss_newton: the positive semi-definite part only (compressed bonds without their
 * transverse term, hinges without the normals' second derivatives), a preconditioner. */

/* [z]_x, row-major. */
static inline void cross_mat(const double z[3], double m[9])
{
    m[0] = 0.0;   m[1] = -z[2]; m[2] = z[1];
    m[3] = z[2];  m[4] = 0.0;   m[5] = -z[0];
    m[6] = -z[1]; m[7] = z[0];  m[8] = 0.0;
}

/* One triangle: unit normal n, |N|, A_i = dN/dx_i = [x_{i+2} - x_{i+1}]_x and
 * D_i = P A_i with P = (I - n n^T)/|N|. */
typedef struct { double n[3], area2, A[3][9], P[9], D[3][9]; } tri_geom;

static inline void mat3_mul(const double *a, const double *b, double *c)
{
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            c[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
}

static void tri_geometry(const idx_t *t, const double *restrict x, tri_geom *G)
{
    const double *p[3] = {x + 3 * t[0], x + 3 * t[1], x + 3 * t[2]};
    double e1[3], e2[3], N[3];
    for (int c = 0; c < 3; ++c) { e1[c] = p[1][c] - p[0][c]; e2[c] = p[2][c] - p[0][c]; }
    N[0] = e1[1] * e2[2] - e1[2] * e2[1];
    N[1] = e1[2] * e2[0] - e1[0] * e2[2];
    N[2] = e1[0] * e2[1] - e1[1] * e2[0];
    G->area2 = sqrt(N[0] * N[0] + N[1] * N[1] + N[2] * N[2]);
    for (int c = 0; c < 3; ++c) G->n[c] = N[c] / G->area2;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            G->P[3 * i + j] = ((i == j) - G->n[i] * G->n[j]) / G->area2;
    for (int i = 0; i < 3; ++i) {
        double d[3];
        const double *a = p[(i + 2) % 3], *b = p[(i + 1) % 3];
        for (int c = 0; c < 3; ++c) d[c] = a[c] - b[c];
        cross_mat(d, G->A[i]);
        mat3_mul(G->P, G->A[i], G->D[i]);
    }
}

/* sign * sum_c w_c d^2 n_c/dX^2 added into the 12x12 H at the slots sl[0..2]:
 * A^T M A + Z, M = (3 (w.n) n n^T - w n^T - n w^T - (w.n) I)/|N|^2,
 * Z_{i,i+1} = -[Pw]_x, Z_{i+1,i} = [Pw]_x. */
static void add_normal_second(const tri_geom *G, const double w[3], const int sl[3], double sign,
                              double H[144])
{
    const double *n = G->n;
    const double wn = w[0] * n[0] + w[1] * n[1] + w[2] * n[2], ia2 = 1.0 / (G->area2 * G->area2);
    double M[9], z[3], zx[9];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            M[3 * i + j] = (3.0 * wn * n[i] * n[j] - w[i] * n[j] - n[i] * w[j] - (i == j) * wn) * ia2;
    for (int i = 0; i < 3; ++i)
        z[i] = G->P[3 * i] * w[0] + G->P[3 * i + 1] * w[1] + G->P[3 * i + 2] * w[2];
    cross_mat(z, zx);
    for (int a = 0; a < 3; ++a) {
        double MA[9];
        mat3_mul(M, G->A[a], MA);  /* M A_a */
        for (int b = 0; b < 3; ++b) {
            double *blk_row = H + 36 * sl[b] + 3 * sl[a];  /* block (b, a): A_b^T M A_a */
            const double *Ab = G->A[b];
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < 3; ++j) {
                    double v = Ab[i] * MA[j] + Ab[3 + i] * MA[3 + j] + Ab[6 + i] * MA[6 + j];
                    if (a == (b + 1) % 3) v -= zx[3 * i + j];
                    else if (b == (a + 1) % 3) v += zx[3 * i + j];
                    blk_row[12 * i + j] += sign * v;
                }
        }
    }
}

static inline void add_block(double *restrict dst, const double *src, int stride, double f)
{
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) dst[3 * i + j] += f * src[stride * i + j];
}

void ps_hessian_cartesian(int64_t nb, const idx_t *restrict bonds, const double *restrict rest, double k,
                          const int64_t *restrict pb,
                          int64_t nh, const idx_t *restrict tri, const idx_t *restrict ha, const idx_t *restrict hb,
                          const idx_t *restrict slot, double kappa, const int64_t *restrict ph,
                          const double *restrict x, int gauss_newton, double *restrict Hx)
{
    for (int64_t e = 0; e < nb; ++e) {
        const idx_t a = bonds[2 * e], b = bonds[2 * e + 1];
        double d[3], K[9];
        for (int c = 0; c < 3; ++c) d[c] = x[3 * b + c] - x[3 * a + c];
        const double L2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2], L = sqrt(L2);
        double t = 1.0 - rest[e] / L;  /* the tension's transverse share */
        if (gauss_newton && t < 0.0) t = 0.0;  /* compression: dropped (PSD) */
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) K[3 * i + j] = k * ((1.0 - t) * d[i] * d[j] / L2 + (i == j) * t);
        const int64_t *p = pb + 4 * e;
        add_block(Hx + 9 * p[0], K, 3, 1.0);
        add_block(Hx + 9 * p[1], K, 3, -1.0);
        add_block(Hx + 9 * p[2], K, 3, -1.0);
        add_block(Hx + 9 * p[3], K, 3, 1.0);
    }
    for (int64_t h = 0; h < nh; ++h) {
        tri_geom Ga, Gb;
        tri_geometry(tri + 3 * ha[h], x, &Ga);
        tri_geometry(tri + 3 * hb[h], x, &Gb);
        const int sa[3] = {0, 1, 2}, sb[3] = {slot[3 * h], slot[3 * h + 1], slot[3 * h + 2]};
        double Dd[36] = {0.0}, H[144] = {0.0}, w[3];  /* Dd: 3 x 12 */
        for (int c = 0; c < 3; ++c) w[c] = Ga.n[c] - Gb.n[c];
        for (int i = 0; i < 3; ++i)
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) {
                    Dd[12 * r + 3 * sa[i] + c] += Ga.D[i][3 * r + c];
                    Dd[12 * r + 3 * sb[i] + c] -= Gb.D[i][3 * r + c];
                }
        for (int i = 0; i < 12; ++i)
            for (int j = i; j < 12; ++j) {
                const double v = Dd[i] * Dd[j] + Dd[12 + i] * Dd[12 + j] + Dd[24 + i] * Dd[24 + j];
                H[12 * i + j] = v;
                H[12 * j + i] = v;
            }
        if (!gauss_newton) {
            add_normal_second(&Ga, w, sa, 1.0, H);
            add_normal_second(&Gb, w, sb, -1.0, H);
        }
        const int64_t *p = ph + 16 * h;
        for (int a = 0; a < 4; ++a)
            for (int b = 0; b < 4; ++b) add_block(Hx + 9 * p[4 * a + b], H + 36 * a + 3 * b, 12, kappa);
    }
}

/* ---- The Hessian of bending with rest angles (petsheet/energy/hessian.py, bend_rest_blocks,
 * states it and is the reference): per hinge, with u = n_a, v = n_b, w = e (the shared edge in
 * a's order) and their 3 x 12 Jacobians Du, Dv, Dw,
 *   H/kappa = -c0 sym(Du^T Dv) - s0 sym(Du^T (-[w]x) Dv + Dv^T (-[u]x) Dw + Dw^T (-[v]x) Du)
 *             - S_u(c0 v + s0 v x w) - S_v(c0 u + s0 w x u) - S_w(s0 u x v),
 * gauss_newton: J^T J with J = Du - c0 Dv + s0 ([w]x Dv - [v]x Dw). */

/* H += f (A^T B C + (A^T B C)^T), A, C: 3 x 12, B: 3 x 3 (NULL: the identity). */
static void add_sym(const double *A, const double *B, const double *C, double f, double H[144])
{
    double BC[36];
    for (int r = 0; r < 3; ++r)
        for (int j = 0; j < 12; ++j)
            BC[12 * r + j] = B ? B[3 * r] * C[j] + B[3 * r + 1] * C[12 + j] + B[3 * r + 2] * C[24 + j] : C[12 * r + j];
    for (int i = 0; i < 12; ++i)
        for (int j = 0; j < 12; ++j) {
            const double v = f * (A[i] * BC[j] + A[12 + i] * BC[12 + j] + A[24 + i] * BC[24 + j]);
            H[12 * i + j] += v;
            H[12 * j + i] += v;
        }
}

static inline void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1]; c[1] = a[2] * b[0] - a[0] * b[2]; c[2] = a[0] * b[1] - a[1] * b[0];
}

void ps_hessian_bend_rest(int64_t nh, const idx_t *restrict tri, const idx_t *restrict ha, const idx_t *restrict hb,
                          const idx_t *restrict slot, const double *restrict c0, const double *restrict s0,
                          double kappa, const int64_t *restrict ph, const double *restrict x, int gauss_newton,
                          double *restrict Hx)
{
    for (int64_t h = 0; h < nh; ++h) {
        tri_geom Ga, Gb;
        const idx_t *ta = tri + 3 * ha[h];
        tri_geometry(ta, x, &Ga);
        tri_geometry(tri + 3 * hb[h], x, &Gb);
        const int sa[3] = {0, 1, 2}, sb[3] = {slot[3 * h], slot[3 * h + 1], slot[3 * h + 2]};
        int shared[3] = {0, 0, 0};
        for (int k = 0; k < 3; ++k)
            if (sb[k] < 3) shared[sb[k]] = 1;
        int ip = 0; /* the edge (ta[ip], ta[ip+1]) in alpha's order */
        for (int i = 0; i < 3; ++i)
            if (shared[i] && shared[(i + 1) % 3]) { ip = i; break; }
        const int iq = (ip + 1) % 3;
        const double *P0 = x + 3 * ta[ip], *P1 = x + 3 * ta[iq];
        double e[3], d[3];
        for (int c = 0; c < 3; ++c) d[c] = P1[c] - P0[c];
        const double L = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (int c = 0; c < 3; ++c) e[c] = d[c] / L;
        double Du[36] = {0.0}, Dv[36] = {0.0}, Dw[36] = {0.0}, H[144] = {0.0};
        for (int i = 0; i < 3; ++i)
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) {
                    Du[12 * r + 3 * sa[i] + c] = Ga.D[i][3 * r + c];
                    Dv[12 * r + 3 * sb[i] + c] = Gb.D[i][3 * r + c];
                }
        for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c) {
                const double pe = ((r == c) - e[r] * e[c]) / L;
                Dw[12 * r + 3 * iq + c] += pe;
                Dw[12 * r + 3 * ip + c] -= pe;
            }
        const double *u = Ga.n, *v = Gb.n, C0 = c0[h], S0 = s0[h];
        double ex[9], ux[9], vx[9];
        cross_mat(e, ex); cross_mat(u, ux); cross_mat(v, vx);
        if (gauss_newton) {
            double J[36];
            for (int r = 0; r < 3; ++r)
                for (int j = 0; j < 12; ++j) {
                    double t = Du[12 * r + j] - C0 * Dv[12 * r + j];
                    for (int m = 0; m < 3; ++m) t += S0 * (ex[3 * r + m] * Dv[12 * m + j] - vx[3 * r + m] * Dw[12 * m + j]);
                    J[12 * r + j] = t;
                }
            for (int i = 0; i < 12; ++i)
                for (int j = 0; j < 12; ++j) H[12 * i + j] = J[i] * J[j] + J[12 + i] * J[12 + j] + J[24 + i] * J[24 + j];
        } else {
            double mex[9], mux[9], mvx[9], wa[3], wb[3], y[3], t[3];
            for (int k = 0; k < 9; ++k) { mex[k] = -ex[k]; mux[k] = -ux[k]; mvx[k] = -vx[k]; }
            add_sym(Du, NULL, Dv, -C0, H);
            add_sym(Du, mex, Dv, -S0, H);
            add_sym(Dv, mux, Dw, -S0, H);
            add_sym(Dw, mvx, Du, -S0, H);
            cross3(v, e, t);
            for (int c = 0; c < 3; ++c) wa[c] = C0 * v[c] + S0 * t[c];
            cross3(e, u, t);
            for (int c = 0; c < 3; ++c) wb[c] = C0 * u[c] + S0 * t[c];
            add_normal_second(&Ga, wa, sa, -1.0, H);
            add_normal_second(&Gb, wb, sb, -1.0, H);
            cross3(u, v, t);
            for (int c = 0; c < 3; ++c) y[c] = S0 * t[c];
            /* the edge direction's second derivative with weight y: M on (p,p), (q,q), -M on (p,q), (q,p) */
            const double ye = y[0] * e[0] + y[1] * e[1] + y[2] * e[2], iL2 = 1.0 / (L * L);
            for (int i = 0; i < 3; ++i)
                for (int j = 0; j < 3; ++j) {
                    const double M = (3.0 * ye * e[i] * e[j] - y[i] * e[j] - e[i] * y[j] - (i == j) * ye) * iL2;
                    H[12 * (3 * ip + i) + 3 * ip + j] -= M;
                    H[12 * (3 * iq + i) + 3 * iq + j] -= M;
                    H[12 * (3 * ip + i) + 3 * iq + j] += M;
                    H[12 * (3 * iq + i) + 3 * ip + j] += M;
                }
        }
        const int64_t *p = ph + 16 * h;
        for (int a = 0; a < 4; ++a)
            for (int b = 0; b < 4; ++b) add_block(Hx + 9 * p[4 * a + b], H + 36 * a + 3 * b, 12, kappa);
    }
}

/* Hq[p] = J[r_p]^T Hx[p] J[c_p] per pair (J: dx/dq per local vertex, row-major 3x3). */
void ps_hessian_pullback(int64_t np, const int64_t *restrict pr, const int64_t *restrict pc,
                         const double *restrict J, const double *restrict Hx, double *restrict Hq)
{
    for (int64_t p = 0; p < np; ++p) {
        const double *Jr = J + 9 * pr[p], *Jc = J + 9 * pc[p], *B = Hx + 9 * p;
        double BJ[9];
        mat3_mul(B, Jc, BJ);
        double *out = Hq + 9 * p;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
                out[3 * i + j] = Jr[i] * BJ[j] + Jr[3 + i] * BJ[3 + j] + Jr[6 + i] * BJ[6 + j];
    }
}

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_ckernel",
                                    "petsheet's compiled energy kernel (used through ctypes)", -1, NULL};

PyMODINIT_FUNC PyInit__ckernel(void) { return PyModule_Create(&moddef); }
