/* Bounding-volume box sums of dragnet.dem_hook in C (plain C99, no Python headers).
 *
 * dn_box_sums: for M axis-aligned cubes (centre = a particle, half-side h) and N spheres, the
 * volume and surface of all spheres inside each cube, of the large spheres only, and of the
 * centred sphere itself. Same conventions and closed forms as _features._box_sums (single
 * flow frame) and _geometry._cut_centred_unit / _cut_unit / _corner_unit / _edge_unit, which
 * this file ports (see their docstrings for the derivation).
 *
 * Neighbours: large and small spheres are binned separately into uniform cell grids (cells
 * sorted column by column, z fastest, by a counting sort; one 64-byte record per sphere). For
 * a cube, the cells within its half-side plus the group's largest radius are visited column by
 * column; the cells of a column that lie wholly inside the cube shrunk by that radius hold only
 * spheres wholly inside the cube, whose sums come from prefix sums (double-double, so that
 * differences keep full relative precision); the other cells' spheres are classified one by
 * one exactly as in the numpy path (inside: d <= -r; cut: |d| < r; d = Chebyshev distance to
 * the box surface). A cut pair of equal spheres centred in equal cubes is computed once for
 * both cubes.
 *
 * Cut spheres are queued in batches: their cap terms are planned, and their edge and corner
 * pieces evaluated, in loops the compiler vectorises (AVX2 and AVX-512 clones on x86-64 with
 * GCC, chosen at load time). The loops use the same IEEE operations lane by lane and no fused
 * multiply-adds, so every clone gives the same values bit for bit.
 *
 * Differences from the numpy formulas (same quantities to ~1e-15): the corner and edge pieces
 * use the Gauss-Bonnet form of the spherical part (6 and 3 arctangents instead of 10 and 4),
 * and atan2 is a Cephes-style rational approximation (within 2 ulp of glibc's; no libm
 * dependence, so results do not change with the C library).
 *
 * dn_nearest_large: the nearest large sphere by surface gap, ties to the lowest index, as
 * _features._nearest_large, by a ring search in a cell grid.
 *
 * Threads: both entry points take a thread count. The cubes (queries) are cut into chunks of
 * DN_CHUNK cubes of the visiting order, which the POSIX threads take in turn (thread t: chunks
 * t, t + T, ...); each thread adds into its own buffer (the pair symmetry writes into other
 * cubes' sums) and the buffers are summed in thread order, so a result does not depend on
 * scheduling; with one thread the sums go straight into the output. Different thread counts
 * agree to round-off (~1e-16 relative).
 *
 * Memory: the scratch memory of a call is kept for the next call (see "scratch memory");
 * dn_release frees it.
 *
 * Built by dragnet/dem_hook/_ckernel.py with  cc -O3 -fPIC -shared -std=c99 -ffp-contract=off
 * -fno-math-errno -fno-trapping-math -pthread.
 */
#define _POSIX_C_SOURCE 200809L
#include <float.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define DN_ABI 3
/* fewer cubes than this per thread: not worth a thread */
#define DN_MIN_PER_THREAD 512
/* cubes per chunk of a thread: the threads take chunks in turn (balance, same for every run) */
#define DN_CHUNK 256
#define HALF_PI 1.57079632679489661923132169163975144
#define PI 3.14159265358979323846264338327950288
#define TINY 1e-300
#ifndef DN_COST_COLUMN
#define DN_COST_COLUMN 6.0
#endif
#ifndef DN_COST_CAND
#define DN_COST_CAND 4.0
#endif

int dn_abi(void) { return DN_ABI; }


/* atan2(y, x) for x >= 0: Cephes' atan (rational approximation on |t| <= 0.66 after the
 * reduction t = (n - d) / (n + d) about pi/4), within 2 ulp of glibc's and twice as fast; and
 * the same on every platform (no libm dependence). */
#define PIO2_HI 1.57079632679489655800e+00
#define PIO2_LO 6.12323399573676603587e-17
#define PIO4_HI 7.85398163397448278999e-01
#define PIO4_LO 3.06161699786838301793e-17
static inline double atan_red(double x)
{
    double z = x * x;
    double p = (((-8.750608600031904122785e-1 * z - 1.615753718733365076637e1) * z
                 - 7.500855792314704667340e1) * z - 1.228866684490136173410e2) * z
               - 6.485021904942025371773e1;
    double q = ((((z + 2.485846490142306297962e1) * z + 1.650270098316988542046e2) * z
                 + 4.328810604912902668951e2) * z + 4.853903996359136964868e2) * z
               + 1.945506571482613964425e2;
    return x + x * (z * p / q);
}

/* y of any sign (negative only from rounding, for an angle about 0: -atan2(-y, x)); written
 * without branches, so that the loops using it vectorise */
static inline double atan2_pos(double y, double x)
{
    double ay = fabs(y);
    int swap = ay > x;
    double n = swap ? x : ay, d = swap ? ay : x;
    int red = !(n <= 0.66 * d);
    double num = red ? n - d : n, den = red ? n + d : d;
    int ok = d > 0.0;
    double t = atan_red(num / (ok ? den : 1.0));
    double r = red ? PIO4_HI + (t + PIO4_LO) : t;
    r = swap ? (PIO2_HI - r) + PIO2_LO : r;
    r = ok ? r : 0.0;
    return y < 0.0 ? -r : r;
}

/* ------------------------------------------------------------------ closed forms (unit ball) */
/* _geometry._corner_unit: a, b, c >= 0, (a, b) != (0, 0), a^2 + b^2 + c^2 < 1.
 * Same quantities, fewer arctangents (6 instead of 10): the spherical part by Gauss-Bonnet,
 *   S = alpha_ab + alpha_ac + alpha_bc - pi - a phi_a - b phi_b - c phi_c,
 * with alpha_ab = atan2(zm, a b) the corner angle where the circles x = a and y = b meet (and so
 * on) and phi_a the angle of the arc on the circle x = a (geodesic curvature a / rho_a times the
 * length rho_a phi_a); phi_a = t_zb - t_c_ac of the numpy formula, as one atan2 of the cross and
 * dot products of the arc's end points. The flat faces are those of the numpy formula. */
static inline void corner_unit(double a, double b, double c, double *vol, double *area)
{
    double a2 = a * a, b2 = b * b, c2 = c * c;
    double t;
    t = 1.0 - a2 - b2;
    double zm = sqrt(t > 0.0 ? t : 0.0);
    t = 1.0 - a2 - c2;
    double sac = sqrt(t > 0.0 ? t : 0.0);
    t = 1.0 - b2 - c2;
    double sbc = sqrt(t > 0.0 ? t : 0.0);
    double phi_a = atan2_pos(sac * zm - c * b, sac * b + c * zm);
    double phi_b = atan2_pos(sbc * zm - c * a, sbc * a + c * zm);
    double phi_c = atan2_pos(sbc * sac - b * a, sbc * a + b * sac);
    double s = atan2_pos(zm, a * b) + atan2_pos(sac, a * c) + atan2_pos(sbc, b * c) - PI
               - a * phi_a - b * phi_b - c * phi_c;
    double fa = 0.5 * (1.0 - a2) * phi_a - 0.5 * (b * zm + c * sac) + b * c;
    double fb = 0.5 * (1.0 - b2) * phi_b - 0.5 * (a * zm + c * sbc) + a * c;
    double fc = 0.5 * (1.0 - c2) * phi_c - 0.5 * (a * sac + b * sbc) + a * b;
    *vol = (s - a * fa - b * fb - c * fc) / 3.0;
    *area = s;
}

/* _geometry._edge_unit: (a, b) != (0, 0); zero when a^2 + b^2 >= 1. With 3 arctangents:
 * atan2(a zm, b) + atan2(b zm, a) = atan2(zm, a b) (the corner angle, as above). */
static inline void edge_piece(double a, double b, double *vol, double *area) /* t > 0 */
{
    double t = 1.0 - a * a - b * b;
    double zm = sqrt(t);
    double t_zb = atan2_pos(zm, b);
    double t_za = atan2_pos(zm, a);
    double s = atan2_pos(zm, a * b) - a * t_zb - b * t_za;
    double fa = 0.5 * (1.0 - a * a) * t_zb - 0.5 * b * zm;
    double fb = 0.5 * (1.0 - b * b) * t_za - 0.5 * a * zm;
    *vol = (s - a * fa - b * fb) / 3.0;
    *area = s;
}

static void edge_unit(double a, double b, double *vol, double *area)
{
    if (!(1.0 - a * a - b * b > 0.0)) {
        *vol = 0.0;
        *area = 0.0;
        return;
    }
    edge_piece(a, b, vol, area);
}

/* _geometry._corner_terms for one triple of thresholds in [0, 1) */
static void corner_terms(double t0, double t1, double t2, double *vol, double *area)
{
    double a = t0, b = t1, c = t2, tmp;
    if (a < b) { tmp = a; a = b; b = tmp; }
    if (b < c) { tmp = b; b = c; c = tmp; }
    if (a < b) { tmp = a; a = b; b = tmp; }
    if (a <= 0.0) {
        *vol = PI / 6.0;
        *area = HALF_PI;
        return;
    }
    if (!(a * a + b * b + c * c < 1.0)) {
        *vol = 0.0;
        *area = 0.0;
        return;
    }
    if (b <= 0.0) {
        double u = 1.0 - a;
        *vol = PI / 12.0 * u * u * (2.0 + a);
        *area = HALF_PI * u;
    } else if (c <= 0.0) {
        edge_unit(a, b, vol, area);
    } else {
        corner_unit(a, b, c, vol, area);
    }
}

/* _geometry._cut_unit for one box [lo, hi] (unit ball at the origin) */
static void cut_unit(const double lo[3], const double hi[3], double *vol, double *area)
{
    double T[3][3], C[3][3];
    int nk[3];
    for (int k = 0; k < 3; ++k) {
        int straddle = lo[k] < 0.0 && hi[k] > 0.0;
        int neg = hi[k] <= 0.0 && !straddle;
        int n = 0;
        T[k][n] = straddle ? 0.0 : (neg ? -hi[k] : lo[k]);
        C[k][n++] = straddle ? 2.0 : 1.0;
        double t1 = neg ? -lo[k] : hi[k];
        if (t1 < 1.0) {
            T[k][n] = t1;
            C[k][n++] = -1.0;
        }
        if (straddle && -lo[k] < 1.0) {
            T[k][n] = -lo[k];
            C[k][n++] = -1.0;
        }
        nk[k] = n;
    }
    double v = 0.0, s = 0.0;
    for (int i = 0; i < nk[0]; ++i)
        for (int j = 0; j < nk[1]; ++j)
            for (int l = 0; l < nk[2]; ++l) {
                double cv, ca, w = C[0][i] * C[1][j] * C[2][l];
                corner_terms(T[0][i], T[1][j], T[2][l], &cv, &ca);
                v += w * cv;
                s += w * ca;
            }
    *vol = v;
    *area = s;
}

static inline double cap_vol(double x) { return PI / 12.0 * (1.0 - x) * (1.0 - x) * (2.0 + x); }

/* ------------------------------------------------------------------ batched closed forms */
/* The cut spheres of a run of cubes are queued in a batch; their cap and constant terms
 * (plan_batch, the inclusion-exclusion of _geometry._cut_centred_unit) and their edge and
 * corner pieces (edge_batch, corner_batch: loops over edge_piece and corner_unit, which are
 * branch-free) are computed in loops the compiler vectorises, and apply_batch adds them in the
 * order of the scalar sum. Lane by lane the loops use the same IEEE operations (+, -, *, /,
 * sqrt are exact per lane; -ffp-contract=off forbids fused multiply-adds), so every clone and
 * a scalar build give the same values bit for bit. With GCC on x86-64 Linux the loops carry
 * AVX-512 and AVX2 clones picked at load time. */
/* target_clones needs ifunc: GCC on x86-64 Linux with glibc */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) \
    && defined(__GLIBC__) && !defined(DN_NO_CLONES)
#define DN_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define DN_CLONES
#endif

/* edge_unit for n pairs with 1 - a^2 - b^2 > 0 */
DN_CLONES static void edge_batch(int n, const double *restrict A, const double *restrict B,
                                 double *restrict V, double *restrict S)
{
    for (int i = 0; i < n; ++i)
        edge_piece(A[i], B[i], V + i, S + i);
}

/* corner_unit for n triples */
DN_CLONES static void corner_batch(int n, const double *restrict A, const double *restrict B,
                                   const double *restrict C, double *restrict V,
                                   double *restrict S)
{
    for (int i = 0; i < n; ++i)
        corner_unit(A[i], B[i], C[i], V + i, S + i);
}

#define DN_BATCH 256
#define DN_EZERO (3 * DN_BATCH) /* edge slot that stays zero: the missing edge pieces */
#define DN_CZERO DN_BATCH       /* corner slot that stays zero: no corner piece */
/* cut spheres of a run of cubes waiting for their parts; out (5, m) receives them */
typedef struct {
    int n;
    /* per cut: offsets from the cube centre (>= 0), 1 / r, r^2, r^3, cube half-side */
    double ax[DN_BATCH], ay[DN_BATCH], az[DN_BATCH], inv[DN_BATCH];
    double r2[DN_BATCH], r3[DN_BATCH], h[DN_BATCH];
    int64_t q[DN_BATCH], q2[DN_BATCH]; /* cube, and the pair-symmetry partner cube or -1 */
    unsigned char lg[DN_BATCH];        /* sphere of the large group (skeleton volume) */
    /* plan: unit-ball volume and area of the caps and constants, thresholds, which pieces */
    double bv[DN_BATCH], bs[DN_BATCH], th0[DN_BATCH], th1[DN_BATCH], th2[DN_BATCH];
    double ew[DN_BATCH], cw[DN_BATCH];
    int flags[DN_BATCH]; /* bits 0-2: edge pieces (0, 1), (0, 2), (1, 2); 3: corner; 4: wide */
    int es0[DN_BATCH], es1[DN_BATCH], es2[DN_BATCH], cs[DN_BATCH]; /* their slots */
    double ea[3 * DN_BATCH + 1], eb[3 * DN_BATCH + 1], ev[3 * DN_BATCH + 1], es[3 * DN_BATCH + 1];
    double xa[DN_BATCH + 1], xb[DN_BATCH + 1], xc[DN_BATCH + 1];
    double xv[DN_BATCH + 1], xs[DN_BATCH + 1];
} batch_t;

/* the cap and constant terms of the inclusion-exclusion of a ball centred at (u0, u1, u2) >= 0
 * in the cube [-hu, hu]^3, hu >= 1 (_geometry._cut_centred_unit; one face cut included), and
 * which edge and corner pieces it needs, for cuts [0, n); branch-free, vectorised */
DN_CLONES static void plan_batch(batch_t *restrict B, int n)
{
    for (int k = 0; k < n; ++k) {
        double inv = B->inv[k];
        double hu = B->h[k] * inv;
        double t0 = hu - B->ax[k] * inv, t1 = hu - B->ay[k] * inv, t2 = hu - B->az[k] * inv;
        int o0 = t0 < 0.0, o1 = t1 < 0.0, o2 = t2 < 0.0;
        int c0 = t0 >= 1.0, c1 = t1 >= 1.0, c2 = t2 >= 1.0; /* uncut */
        double u;
        u = fabs(t0);
        u = u > TINY ? u : TINY;
        double h0 = u < 1.0 ? u : 1.0;
        u = fabs(t1);
        u = u > TINY ? u : TINY;
        double h1 = u < 1.0 ? u : 1.0;
        u = fabs(t2);
        u = u > TINY ? u : TINY;
        double h2 = u < 1.0 ? u : 1.0;
        int n_out = o0 + o1 + o2;
        int odd = n_out & 1, none = n_out == 0;
        double v = none ? 4.0 / 3.0 * PI : 0.0;
        double s = none ? 4.0 * PI : 0.0;
        double w = none ? -4.0 : 4.0;
        /* a cap where the face is cut and the ball's centre is inside (all), or outside it
         * alone; a term not added is a no-op of the scalar sum (v is never -0.0) */
        int one = n_out == 1;
        int k0 = (!c0) & (none | (one & o0));
        int k1 = (!c1) & (none | (one & o1));
        int k2 = (!c2) & (none | (one & o2));
        v += k0 ? w * cap_vol(h0) : 0.0;
        s += k0 ? w * HALF_PI * (1.0 - h0) : 0.0;
        v += k1 ? w * cap_vol(h1) : 0.0;
        s += k1 ? w * HALF_PI * (1.0 - h1) : 0.0;
        v += k2 ? w * cap_vol(h2) : 0.0;
        s += k2 ? w * HALF_PI * (1.0 - h2) : 0.0;
        /* edge pieces (0, 1), (0, 2), (1, 2): both faces cut, the third face not passed, and
         * edge_unit nonzero (1 - a^2 - b^2 > 0); the corner: all cut, inside the ball */
        int e01 = (!c0) & (!c1) & (!o2) & (1.0 - h0 * h0 - h1 * h1 > 0.0);
        int e02 = (!c0) & (!c2) & (!o1) & (1.0 - h0 * h0 - h2 * h2 > 0.0);
        int e12 = (!c1) & (!c2) & (!o0) & (1.0 - h1 * h1 - h2 * h2 > 0.0);
        int cn = (!c0) & (!c1) & (!c2) & (h0 * h0 + h1 * h1 + h2 * h2 < 1.0);
        B->bv[k] = v;
        B->bs[k] = s;
        B->th0[k] = h0;
        B->th1[k] = h1;
        B->th2[k] = h2;
        B->ew[k] = odd ? -2.0 : 2.0;
        B->cw[k] = odd ? 1.0 : -1.0;
        B->flags[k] = e01 | (e02 << 1) | (e12 << 2) | (cn << 3) | ((hu < 1.0) << 4);
    }
}

/* the parts of cuts [0, n): pieces into their slots (missing ones: the zero slot), in the
 * order of the scalar sum (caps, edges (0, 1), (0, 2), (1, 2), corner) */
DN_CLONES static void apply_batch(batch_t *restrict B, int n, double *restrict V,
                                  double *restrict S)
{
    for (int k = 0; k < n; ++k) {
        double ew = B->ew[k], cw = B->cw[k];
        double v = B->bv[k], s = B->bs[k];
        v += ew * B->ev[B->es0[k]];
        s += ew * B->es[B->es0[k]];
        v += ew * B->ev[B->es1[k]];
        s += ew * B->es[B->es1[k]];
        v += ew * B->ev[B->es2[k]];
        s += ew * B->es[B->es2[k]];
        v += cw * B->xv[B->cs[k]];
        s += cw * B->xs[B->cs[k]];
        V[k] = v * B->r3[k];
        S[k] = s * B->r2[k];
    }
}

/* evaluate the batch and add every cut into out (5, m); empties the batch */
static void batch_flush(batch_t *B, double *out, int64_t m)
{
    int n = B->n;
    if (n == 0)
        return;
    plan_batch(B, n);
    /* the pieces each cut needs, compacted without branches */
    int ne = 0, nc = 0;
    for (int k = 0; k < n; ++k) {
        int f = B->flags[k];
        f = f & 16 ? 0 : f; /* a wide ball is done below, at once */
        int e;
        B->ea[ne] = B->th0[k];
        B->eb[ne] = B->th1[k];
        e = f & 1;
        B->es0[k] = e ? ne : DN_EZERO;
        ne += e;
        B->ea[ne] = B->th0[k];
        B->eb[ne] = B->th2[k];
        e = (f >> 1) & 1;
        B->es1[k] = e ? ne : DN_EZERO;
        ne += e;
        B->ea[ne] = B->th1[k];
        B->eb[ne] = B->th2[k];
        e = (f >> 2) & 1;
        B->es2[k] = e ? ne : DN_EZERO;
        ne += e;
        B->xa[nc] = B->th0[k];
        B->xb[nc] = B->th1[k];
        B->xc[nc] = B->th2[k];
        e = (f >> 3) & 1;
        B->cs[k] = e ? nc : DN_CZERO;
        nc += e;
    }
    edge_batch(ne, B->ea, B->eb, B->ev, B->es);
    corner_batch(nc, B->xa, B->xb, B->xc, B->xv, B->xs);
    B->ev[DN_EZERO] = B->es[DN_EZERO] = 0.0;
    B->xv[DN_CZERO] = B->xs[DN_CZERO] = 0.0;
    double V[DN_BATCH], S[DN_BATCH];
    apply_batch(B, n, V, S);
    for (int k = 0; k < n; ++k) {
        if (B->flags[k] & 16) { /* a ball wider than the cube (rare): the general form */
            double lo[3], hi[3], v, s, inv = B->inv[k], hu = B->h[k] * inv;
            double uu[3] = {B->ax[k] * inv, B->ay[k] * inv, B->az[k] * inv};
            for (int i = 0; i < 3; ++i) {
                lo[i] = -hu - uu[i];
                hi[i] = hu - uu[i];
            }
            cut_unit(lo, hi, &v, &s);
            V[k] = v * B->r3[k];
            S[k] = s * B->r2[k];
        }
        double cv = V[k], ca = S[k];
        int64_t q = B->q[k], q2 = B->q2[k];
        out[q] += cv;
        out[m + q] += ca;
        if (B->lg[k])
            out[2 * m + q] += cv;
        if (q2 >= 0) {
            out[q2] += cv;
            out[m + q2] += ca;
            if (B->lg[k])
                out[2 * m + q2] += cv;
        }
    }
    B->n = 0;
}

/* a sphere centred in its cube (_geometry._volume_area with c = 0, lo = -h, hi = h) */
static void own_sphere(double r, double h, double *vol, double *area)
{
    double inv = 1.0 / r;
    double hu = h * inv;
    if (hu >= 1.0) { /* ulo = -hu <= -1 and uhi >= 1: wholly inside */
        *vol = 4.0 / 3.0 * PI * (r * r * r);
        *area = 4.0 * PI * (r * r);
        return;
    }
    double lo[3] = {-h * inv, -h * inv, -h * inv}, hi[3] = {h * inv, h * inv, h * inv};
    double v, s;
    cut_unit(lo, hi, &v, &s);
    *vol = v * (r * r * r);
    *area = s * (r * r);
}

/* ------------------------------------------------------------------ scratch memory */
/* The scratch memory of one call (cell grids, orders, thread buffers) comes from a bump
 * allocator over blocks. The blocks of a call are kept for the next one: fresh pages cost a
 * fault and a zeroing each, ~10 % of a call at 1e5 spheres. The kept memory (as much as the
 * largest call so far needed) serves one call at a time: a call that finds it in use gets
 * blocks of its own, freed when it returns. dn_release() frees it. */
typedef struct chunk {
    struct chunk *next;
    size_t size, used;
} chunk_t;

typedef struct {
    chunk_t *head;
    int kept; /* holds the kept memory (and its lock) */
} arena_t;

static pthread_mutex_t kept_lock = PTHREAD_MUTEX_INITIALIZER;
static chunk_t *kept_chunks = NULL;

static void arena_open(arena_t *A)
{
    A->head = NULL;
    A->kept = pthread_mutex_trylock(&kept_lock) == 0;
    if (A->kept) {
        A->head = kept_chunks;
        kept_chunks = NULL;
        for (chunk_t *c = A->head; c; c = c->next)
            c->used = 0;
    }
}

/* 64-byte aligned, uninitialised; NULL if memory ran out */
static void *arena_alloc(arena_t *A, size_t bytes)
{
    bytes = (bytes + 63) & ~(size_t)63;
    for (chunk_t *c = A->head; c; c = c->next)
        if (c->size - c->used >= bytes) {
            char *base = (char *)(((uintptr_t)(c + 1) + 63) & ~(uintptr_t)63);
            void *p = base + c->used;
            c->used += bytes;
            return p;
        }
    size_t size = bytes > ((size_t)1 << 20) ? bytes : ((size_t)1 << 20);
    if (A->head && size < 2 * A->head->size)
        size = 2 * A->head->size;
    chunk_t *c = malloc(sizeof(chunk_t) + 64 + size);
    if (!c)
        return NULL;
    c->size = size;
    c->used = 0;
    c->next = A->head;
    A->head = c;
    return arena_alloc(A, bytes);
}

static void *arena_zalloc(arena_t *A, size_t bytes)
{
    void *p = arena_alloc(A, bytes);
    if (p)
        memset(p, 0, bytes);
    return p;
}

static void free_chunks(chunk_t *c)
{
    while (c) {
        chunk_t *next = c->next;
        free(c);
        c = next;
    }
}

static void arena_close(arena_t *A)
{
    if (!A->kept) {
        free_chunks(A->head);
        return;
    }
    /* several blocks: keep one as large as all of them (touched once, on the next call) */
    if (A->head && A->head->next) {
        size_t total = 0;
        for (chunk_t *c = A->head; c; c = c->next)
            total += c->size;
        free_chunks(A->head);
        A->head = malloc(sizeof(chunk_t) + 64 + total);
        if (A->head) {
            A->head->next = NULL;
            A->head->size = total;
            A->head->used = 0;
        }
    }
    kept_chunks = A->head;
    pthread_mutex_unlock(&kept_lock);
}

/* free the kept scratch memory (the next call allocates it again) */
void dn_release(void)
{
    pthread_mutex_lock(&kept_lock);
    free_chunks(kept_chunks);
    kept_chunks = NULL;
    pthread_mutex_unlock(&kept_lock);
}

/* ------------------------------------------------------------------ cell grid */
typedef struct {
    int64_t n;          /* spheres */
    double lo[3];       /* grid origin */
    double w, inv_w;    /* cell side */
    int64_t nc[3];      /* cells per axis */
    double margin;      /* covers the rounding of cell assignment */
    double rmax;        /* largest radius (candidate and interior margin) */
    int64_t *cstart;    /* (ncell + 1): first sorted sphere of each cell */
    double *rec;  /* per sorted sphere one 64-byte line: x, y, z, r, volume, area, 1 / r, r^3 */
    int64_t *pid;                        /* original index of each sorted sphere */
    double *sv_h, *sv_l, *sa_h, *sa_l;   /* (n + 1) prefix sums of pv, pa (double-double) */
} grid_t;


static inline int64_t cell_of(double v, double lo, double inv_w, int64_t nc)
{
    double f = floor((v - lo) * inv_w);
    if (f < 0.0)
        return 0;
    if (f > (double)(nc - 1))
        return nc - 1;
    return (int64_t)f;
}

/* cost model of one cube query with cell side w: columns visited + spheres classified */
static double query_cost(double w, double hq, double rmax, double rho)
{
    double H = hq + rmax;
    double span = 2.0 * H / w + 1.0; /* cells along one axis */
    double cand = rho * pow(2.0 * H + w, 3.0);
    double hin = 2.0 * (hq - rmax) - w;
    double inner = hin > 0.0 ? rho * hin * hin * hin : 0.0;
    return DN_COST_COLUMN * span * span + DN_COST_CAND * (cand - inner);
}

/* bin spheres idx[0..n) of (y, r); hq: typical cube half-side; returns 0 or -1 (no memory) */
static int grid_build(grid_t *g, const double *y, const double *r, const int64_t *idx, int64_t n,
                      double hq, arena_t *A)
{
    memset(g, 0, sizeof(*g));
    g->n = n;
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    double rmax = 0.0, scale = 0.0;
    for (int64_t i = 0; i < n; ++i) {
        const double *p = y + 3 * idx[i];
        for (int k = 0; k < 3; ++k) {
            if (p[k] < lo[k]) lo[k] = p[k];
            if (p[k] > hi[k]) hi[k] = p[k];
        }
        if (r[idx[i]] > rmax) rmax = r[idx[i]];
    }
    double ext[3], vol = 1.0;
    for (int k = 0; k < 3; ++k) {
        ext[k] = hi[k] - lo[k];
        double a = fabs(lo[k]) > fabs(hi[k]) ? fabs(lo[k]) : fabs(hi[k]);
        if (a > scale) scale = a;
    }
    g->rmax = rmax;
    /* cell side: the cheapest of a geometric series by the cost model, at most ~2 cells per
     * sphere (memory), at least rmax / 2 */
    double H = hq + rmax;
    double floor_w = 0.0;
    {
        double cap = 2.0 * (double)n + 64.0;
        /* smallest w with prod(ext / w + 1) <= cap, by bisection on a log scale */
        double a = 1e-300, b = 0.0;
        for (int k = 0; k < 3; ++k)
            if (ext[k] > b) b = ext[k];
        b = b > 0.0 ? b : 1.0;
        if ((ext[0] / b + 1.0) * (ext[1] / b + 1.0) * (ext[2] / b + 1.0) <= cap) {
            a = b * 1e-12;
            for (int it = 0; it < 200 && b > a * (1.0 + 1e-3); ++it) {
                double mid = sqrt(a * b);
                double cells = (ext[0] / mid + 1.0) * (ext[1] / mid + 1.0) * (ext[2] / mid + 1.0);
                if (cells <= cap) b = mid; else a = mid;
            }
        }
        floor_w = b;
    }
    for (int k = 0; k < 3; ++k)
        vol *= ext[k] + 2.0 * rmax;
    double rho = vol > 0.0 ? (double)n / vol : 0.0;
    double best_w = 2.0 * H, best_c = INFINITY;
    for (double w = 0.5 * rmax; w <= 4.0 * H; w *= 1.25) {
        if (w < floor_w)
            continue;
        double c = query_cost(w, hq, rmax, rho);
        if (c < best_c) {
            best_c = c;
            best_w = w;
        }
    }
    if (best_w < floor_w) best_w = floor_w;
    if (!(best_w > 0.0) || !isfinite(best_w)) best_w = 1.0;
    g->w = best_w;
    g->inv_w = 1.0 / best_w;
    int64_t ncell = 1;
    for (int k = 0; k < 3; ++k) {
        g->lo[k] = lo[k];
        g->nc[k] = (int64_t)floor(ext[k] * g->inv_w) + 1;
        if (g->nc[k] < 1) g->nc[k] = 1;
        ncell *= g->nc[k];
    }
    g->margin = 1e-9 * best_w + 64.0 * DBL_EPSILON * (scale + best_w);
    g->cstart = arena_zalloc(A, ((size_t)ncell + 1) * sizeof(int64_t));
    int64_t *cid = arena_alloc(A, (size_t)(n > 0 ? n : 1) * sizeof(int64_t));
    g->sv_h = arena_alloc(A, (size_t)(4 * (n + 1)) * sizeof(double));
    g->pid = arena_alloc(A, (size_t)(n > 0 ? n : 1) * sizeof(int64_t));
    g->rec = arena_alloc(A, (size_t)(8 * n + 8) * sizeof(double));
    int64_t *fill = arena_alloc(A, (size_t)ncell * sizeof(int64_t));
    if (!g->cstart || !cid || !g->sv_h || !g->pid || !g->rec || !fill)
        return -1;
    g->sv_l = g->sv_h + (n + 1);
    g->sa_h = g->sv_l + (n + 1);
    g->sa_l = g->sa_h + (n + 1);
    for (int64_t i = 0; i < n; ++i) {
        const double *p = y + 3 * idx[i];
        int64_t cx = cell_of(p[0], lo[0], g->inv_w, g->nc[0]);
        int64_t cy = cell_of(p[1], lo[1], g->inv_w, g->nc[1]);
        int64_t cz = cell_of(p[2], lo[2], g->inv_w, g->nc[2]);
        cid[i] = (cx * g->nc[1] + cy) * g->nc[2] + cz;
        g->cstart[cid[i] + 1]++;
    }
    for (int64_t c = 0; c < ncell; ++c)
        g->cstart[c + 1] += g->cstart[c];
    /* stable counting sort; cid is reused as the fill pointer's target */
    memcpy(fill, g->cstart, (size_t)ncell * sizeof(int64_t));
    for (int64_t i = 0; i < n; ++i) {
        int64_t s = fill[cid[i]]++;
        const double *p = y + 3 * idx[i];
        double ri = r[idx[i]];
        double *rc = g->rec + 8 * s;
        rc[0] = p[0];
        rc[1] = p[1];
        rc[2] = p[2];
        rc[3] = ri;
        rc[4] = (4.0 / 3.0 * PI) * (ri * ri * ri);
        rc[5] = (4.0 * PI) * (ri * ri);
        g->pid[s] = idx[i];
        rc[6] = 1.0 / ri;
        rc[7] = ri * ri * ri;
    }
    /* prefix sums in double-double (TwoSum): a difference of two keeps full precision */
    double vh = 0.0, vl = 0.0, ah = 0.0, al = 0.0;
    g->sv_h[0] = g->sv_l[0] = g->sa_h[0] = g->sa_l[0] = 0.0;
    for (int64_t i = 0; i < n; ++i) {
        double pv = g->rec[8 * i + 4], pa = g->rec[8 * i + 5];
        double s = vh + pv, bb = s - vh;
        vl += (vh - (s - bb)) + (pv - bb);
        vh = s;
        s = ah + pa;
        bb = s - ah;
        al += (ah - (s - bb)) + (pa - bb);
        ah = s;
        g->sv_h[i + 1] = vh;
        g->sv_l[i + 1] = vl;
        g->sa_h[i + 1] = ah;
        g->sa_l[i + 1] = al;
    }
    return 0;
}

#define QUEUE 256

/* Pair symmetry: a sphere j cut by the cube of sphere c has the same part in it as c in the
 * cube of j when both cubes are centres of the query with the same half-side, the spheres have
 * the same radius and group (|y_j - y_c| = |y_c - y_j| exactly): computed once, for the cube
 * visited first, and added to both. */
typedef struct {
    const int64_t *box;   /* per sorted sphere of the grid: its cube, -1 if none (NULL: off) */
    const int64_t *rank;  /* per sorted sphere: position of its cube in the visiting order */
    const double *h;      /* per sorted sphere: half-side of its cube */
    double *out;          /* (5, m) */
    int64_t m, q, qrank;  /* cubes, current cube and its position in the visiting order */
    double rc;            /* radius of the cube's centre sphere */
    int same_group;       /* that sphere belongs to the grid's group */
    int group_large;
    batch_t *batch;       /* cut spheres waiting for their pieces (added into out) */
} pairs_t;

/* the queued cut spheres of cube P->q into the batch (pair symmetry: a pair is planned once,
 * by the cube visited first, for both cubes) */
static void flush_cuts(const grid_t *g, const int64_t *queue, int nq, double cx, double cy,
                       double cz, double h, const pairs_t *P)
{
    batch_t *B = P->batch;
    for (int k = 0; k < nq; ++k) {
        int64_t j = queue[k];
        int64_t q2 = -1;
        const double *rj = g->rec + 8 * j;
        if (P->box && P->same_group && rj[3] == P->rc) {
            q2 = P->box[j];
            if (q2 >= 0 && (q2 == P->q || P->h[j] != h))
                q2 = -1;
            if (q2 >= 0 && P->rank[j] < P->qrank)
                continue; /* added when the cube of j was visited */
        }
        if (B->n == DN_BATCH)
            batch_flush(B, P->out, P->m);
        int b = B->n++;
        B->ax[b] = fabs(rj[0] - cx);
        B->ay[b] = fabs(rj[1] - cy);
        B->az[b] = fabs(rj[2] - cz);
        B->inv[b] = rj[6];
        B->r2[b] = rj[3] * rj[3];
        B->r3[b] = rj[7];
        B->h[b] = h;
        B->q[b] = P->q;
        B->q2[b] = q2;
        B->lg[b] = (unsigned char)P->group_large;
    }
}

/* sums over the spheres of g wholly inside the cube of half-side h centred at c; the cut ones
 * go to the batch P->batch */
static void grid_query(const grid_t *g, const double c[3], double h, const pairs_t *P,
                       double *vol, double *area)
{
    double v = 0.0, s = 0.0; /* classified one by one */
    double iv = 0.0, is = 0.0; /* from prefix sums */
    double H = h + g->rmax + g->margin;
    int64_t i0[3], i1[3], a0[3], a1[3];
    double hin = h - g->rmax - g->margin; /* cells within c ± hin hold only inner spheres */
    int inner = hin > 0.0;
    for (int k = 0; k < 3; ++k) {
        double f0 = floor((c[k] - H - g->lo[k]) * g->inv_w);
        double f1 = floor((c[k] + H - g->lo[k]) * g->inv_w);
        if (f1 < 0.0 || f0 > (double)(g->nc[k] - 1)) {
            *vol = 0.0;
            *area = 0.0;
            return;
        }
        i0[k] = f0 < 0.0 ? 0 : (int64_t)f0;
        i1[k] = f1 > (double)(g->nc[k] - 1) ? g->nc[k] - 1 : (int64_t)f1;
        if (inner) {
            /* cells j with lo + j w >= c - hin and lo + (j + 1) w <= c + hin */
            double b0 = ceil((c[k] - hin - g->lo[k]) * g->inv_w);
            double b1 = floor((c[k] + hin - g->lo[k]) * g->inv_w) - 1.0;
            if (b0 < (double)i0[k]) b0 = (double)i0[k];
            if (b1 > (double)i1[k]) b1 = (double)i1[k];
            if (b0 > b1) {
                a0[k] = 1;
                a1[k] = 0;
            } else {
                a0[k] = (int64_t)b0;
                a1[k] = (int64_t)b1;
            }
        }
    }
    if (inner && (a0[0] > a1[0] || a0[1] > a1[1] || a0[2] > a1[2]))
        inner = 0;
    const double cx = c[0], cy = c[1], cz = c[2];
    const double *rec = g->rec;
    int64_t queue[QUEUE];
    int nq = 0;
    for (int64_t ix = i0[0]; ix <= i1[0]; ++ix) {
        int in_x = inner && ix >= a0[0] && ix <= a1[0];
        for (int64_t iy = i0[1]; iy <= i1[1]; ++iy) {
            const int64_t *cs = g->cstart + (ix * g->nc[1] + iy) * g->nc[2];
            int64_t ranges[2][2];
            int nr;
            if (in_x && iy >= a0[1] && iy <= a1[1]) {
                int64_t p0 = cs[a0[2]], p1 = cs[a1[2] + 1];
                iv += (g->sv_h[p1] - g->sv_h[p0]) + (g->sv_l[p1] - g->sv_l[p0]);
                is += (g->sa_h[p1] - g->sa_h[p0]) + (g->sa_l[p1] - g->sa_l[p0]);
                ranges[0][0] = cs[i0[2]];
                ranges[0][1] = p0;
                ranges[1][0] = p1;
                ranges[1][1] = cs[i1[2] + 1];
                nr = 2;
            } else {
                ranges[0][0] = cs[i0[2]];
                ranges[0][1] = cs[i1[2] + 1];
                nr = 1;
            }
            for (int q = 0; q < nr; ++q) {
                /* branch-free classification; the cut spheres are queued and done below */
                for (int64_t j = ranges[q][0]; j < ranges[q][1]; ++j) {
                    const double *pj = rec + 8 * j;
                    double ax = fabs(pj[0] - cx), ay = fabs(pj[1] - cy), az = fabs(pj[2] - cz);
                    double m = ax > ay ? ax : ay;
                    m = m > az ? m : az;
                    double d = m - h, rj = pj[3];
                    int in = d <= -rj;
                    v += in ? pj[4] : 0.0;
                    s += in ? pj[5] : 0.0;
                    queue[nq] = j;
                    nq += !in && d < rj;
                    if (nq == QUEUE) {
                        flush_cuts(g, queue, nq, cx, cy, cz, h, P);
                        nq = 0;
                    }
                }
            }
        }
    }
    flush_cuts(g, queue, nq, cx, cy, cz, h, P);
    *vol = v + iv;
    *area = s + is;
}

/* ------------------------------------------------------------------ threads */
static int n_threads_for(int nthreads, int64_t m)
{
    int64_t t = nthreads > 1 ? nthreads : 1;
    int64_t cap = m / DN_MIN_PER_THREAD;
    if (t > cap) t = cap;
    if (t > 64) t = 64;
    return t > 1 ? (int)t : 1;
}

typedef struct {
    const grid_t *grids;
    const int *is_large;
    int ng;
    const double *y, *r, *h;
    const uint8_t *large;
    const int64_t *centre, *visit;
    int64_t m;
    int sym;
    int64_t *gbox[2], *grank[2];
    double *gh[2];
} box_job_t;

typedef struct {
    const box_job_t *job;
    int64_t t0, step; /* chunks t0, t0 + step, ... of DN_CHUNK cubes of the visiting order */
    double *out;    /* (3, m) at least: solid volume, area, skeleton volume */
    batch_t *batch; /* the run's cut spheres waiting for their pieces */
} box_run_t;

static void *box_run(void *arg)
{
    const box_run_t *R = arg;
    const box_job_t *J = R->job;
    double *out = R->out;
    int64_t m = J->m;
    pairs_t P;
    P.out = out;
    P.m = m;
    P.batch = R->batch;
    P.batch->n = 0;
    for (int64_t c0 = R->t0 * DN_CHUNK; c0 < m; c0 += R->step * DN_CHUNK) {
        int64_t c1 = c0 + DN_CHUNK < m ? c0 + DN_CHUNK : m;
        for (int64_t t = c0; t < c1; ++t) {
            int64_t q = J->visit[t];
            const double *c = J->y + 3 * J->centre[q];
            P.q = q;
            P.qrank = t;
            P.rc = J->r[J->centre[q]];
            for (int k = 0; k < J->ng; ++k) {
                double v, s;
                P.box = J->sym ? J->gbox[k] : NULL;
                P.rank = J->grank[k];
                P.h = J->gh[k];
                P.group_large = J->is_large[k];
                P.same_group = (J->large[J->centre[q]] != 0) == J->is_large[k];
                grid_query(&J->grids[k], c, J->h[q], &P, &v, &s);
                out[q] += v;
                out[m + q] += s;
                if (J->is_large[k])
                    out[2 * m + q] += v;
            }
        }
    }
    batch_flush(P.batch, out, m);
    return NULL;
}

/* the cube loop on nthreads threads; out (5, m) has its first 3 rows zero */
static int run_box_job(const box_job_t *job, double *out, int nthreads, arena_t *A)
{
    int64_t m = job->m;
    int T = n_threads_for(nthreads, m);
    batch_t *batches[64];
    for (int t = 0; t < T; ++t) /* one 64-byte aligned block each: no line shared by threads */
        if (!(batches[t] = arena_alloc(A, sizeof(batch_t))))
            return -1;
    if (T == 1) {
        box_run_t R = {job, 0, 1, out, batches[0]};
        box_run(&R);
        return 0;
    }
    box_run_t runs[64];
    pthread_t tid[64];
    int started[64];
    double *buf = arena_zalloc(A, (size_t)T * 3 * (size_t)m * sizeof(double));
    if (!buf)
        return -1;
    for (int t = 0; t < T; ++t) {
        runs[t].job = job;
        runs[t].t0 = t;
        runs[t].step = T;
        runs[t].out = buf + (size_t)t * 3 * (size_t)m;
        runs[t].batch = batches[t];
        started[t] = 0;
    }
    for (int t = 1; t < T; ++t)
        started[t] = pthread_create(&tid[t], NULL, box_run, &runs[t]) == 0;
    box_run(&runs[0]);
    for (int t = 1; t < T; ++t) {
        if (started[t])
            pthread_join(tid[t], NULL);
        else
            box_run(&runs[t]); /* no thread: do its run here */
    }
    for (int t = 0; t < T; ++t) {
        const double *b = buf + (size_t)t * 3 * (size_t)m;
        for (int64_t q = 0; q < 3 * m; ++q)
            out[q] += b[q];
    }
    return 0;
}

/* ------------------------------------------------------------------ entry point */
/* y: (n, 3) positions in the flow frame; r: (n,); large: (n,) 0/1; centre: (m,) indices;
 * h: (m,) half-sides; out: (5, m) = solid volume, solid area, skeleton volume, own volume,
 * own area. Returns 0, or -1 if memory ran out. */
int dn_box_sums(int64_t n, const double *y, const double *r, const uint8_t *large, int64_t m,
                const int64_t *centre, const double *h, double *out, int nthreads)
{
    for (int64_t q = 0; q < 5 * m; ++q)
        out[q] = 0.0;
    if (m == 0)
        return 0;
    for (int64_t q = 0; q < m; ++q)
        own_sphere(r[centre[q]], h[q], out + 3 * m + q, out + 4 * m + q);
    if (n == 0)
        return 0;
    arena_t A;
    arena_open(&A);
    int64_t *idx = arena_alloc(&A, (size_t)n * sizeof(int64_t));
    if (!idx) {
        arena_close(&A);
        return -1;
    }
    double hmean = 0.0;
    for (int64_t q = 0; q < m; ++q)
        hmean += h[q];
    hmean /= (double)m;
    grid_t grids[2];
    int is_large[2], ng = 0, rc = 0;
    memset(grids, 0, sizeof(grids));
    for (int gl = 1; gl >= 0; --gl) { /* large first, as the numpy path */
        int64_t k = 0;
        for (int64_t i = 0; i < n; ++i)
            if ((large[i] != 0) == gl)
                idx[k++] = i;
        if (k == 0)
            continue;
        if (grid_build(&grids[ng], y, r, idx, k, hmean, &A) != 0) {
            rc = -1;
            break;
        }
        is_large[ng++] = gl;
    }
    /* visit the cubes in the cell order of the finest grid: neighbours share memory */
    int64_t *visit = NULL, *cnt = NULL;
    if (rc == 0 && ng > 0) {
        const grid_t *g = &grids[0];
        if (ng == 2 && grids[1].nc[0] * grids[1].nc[1] * grids[1].nc[2]
                           > g->nc[0] * g->nc[1] * g->nc[2])
            g = &grids[1];
        int64_t ncell = g->nc[0] * g->nc[1] * g->nc[2];
        visit = arena_alloc(&A, (size_t)m * sizeof(int64_t));
        cnt = arena_zalloc(&A, ((size_t)ncell + 1) * sizeof(int64_t));
        int64_t *key = arena_alloc(&A, (size_t)m * sizeof(int64_t));
        if (!visit || !cnt || !key) {
            rc = -1;
        } else {
            for (int64_t q = 0; q < m; ++q) {
                const double *p = y + 3 * centre[q];
                int64_t cx = cell_of(p[0], g->lo[0], g->inv_w, g->nc[0]);
                int64_t cy = cell_of(p[1], g->lo[1], g->inv_w, g->nc[1]);
                int64_t cz = cell_of(p[2], g->lo[2], g->inv_w, g->nc[2]);
                key[q] = (cx * g->nc[1] + cy) * g->nc[2] + cz;
                cnt[key[q] + 1]++;
            }
            for (int64_t c = 0; c < ncell; ++c)
                cnt[c + 1] += cnt[c];
            for (int64_t q = 0; q < m; ++q)
                visit[cnt[key[q]]++] = q;
        }
    }
    /* pair symmetry (off if a sphere is the centre of two cubes): per sorted sphere of each
     * grid, its cube, that cube's rank in the visiting order and half-side */
    int64_t *box_of = NULL, *rank = NULL, *gbox[2] = {NULL, NULL}, *grank[2] = {NULL, NULL};
    double *gh[2] = {NULL, NULL};
    int sym = 0;
    if (rc == 0) {
        box_of = arena_alloc(&A, (size_t)n * sizeof(int64_t));
        rank = arena_alloc(&A, (size_t)m * sizeof(int64_t));
        sym = box_of && rank;
        if (sym) {
            for (int64_t i = 0; i < n; ++i)
                box_of[i] = -1;
            for (int64_t q = 0; q < m && sym; ++q) {
                if (box_of[centre[q]] >= 0)
                    sym = 0;
                box_of[centre[q]] = q;
            }
            for (int64_t t = 0; t < m; ++t)
                rank[visit[t]] = t;
        }
        for (int k = 0; k < ng && sym; ++k) {
            int64_t gn = grids[k].n;
            gbox[k] = arena_alloc(&A, (size_t)gn * sizeof(int64_t));
            grank[k] = arena_alloc(&A, (size_t)gn * sizeof(int64_t));
            gh[k] = arena_alloc(&A, (size_t)gn * sizeof(double));
            if (!gbox[k] || !grank[k] || !gh[k]) {
                sym = 0;
                break;
            }
            for (int64_t j = 0; j < gn; ++j) {
                int64_t q = box_of[grids[k].pid[j]];
                gbox[k][j] = q;
                grank[k][j] = q >= 0 ? rank[q] : -1;
                gh[k][j] = q >= 0 ? h[q] : 0.0;
            }
        }
    }
    if (rc == 0) {
        box_job_t job;
        job.grids = grids;
        job.is_large = is_large;
        job.ng = ng;
        job.y = y;
        job.r = r;
        job.large = large;
        job.centre = centre;
        job.h = h;
        job.visit = visit;
        job.m = m;
        job.sym = sym;
        for (int k = 0; k < 2; ++k) {
            job.gbox[k] = gbox[k];
            job.grank[k] = grank[k];
            job.gh[k] = gh[k];
        }
        rc = run_box_job(&job, out, nthreads, &A);
    }
    arena_close(&A);
    return rc;
}

/* ------------------------------------------------------------------ nearest large sphere */
/* gap |p - x_j| - r_j over the spheres of g in the cells at Chebyshev cell distance k of cell
 * ci; with pick, the lowest original index among gaps <= limit instead of the smallest gap */
static void ring_scan(const grid_t *g, const int64_t ci[3], int64_t k, const double p[3],
                      double *gmin, int pick, double limit, int64_t *best)
{
    int64_t lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
        lo[a] = ci[a] - k;
        hi[a] = ci[a] + k;
    }
    for (int64_t ix = lo[0] < 0 ? 0 : lo[0]; ix <= hi[0] && ix < g->nc[0]; ++ix) {
        int edge_x = ix == lo[0] || ix == hi[0];
        for (int64_t iy = lo[1] < 0 ? 0 : lo[1]; iy <= hi[1] && iy < g->nc[1]; ++iy) {
            int edge_xy = edge_x || iy == lo[1] || iy == hi[1];
            const int64_t *cs = g->cstart + (ix * g->nc[1] + iy) * g->nc[2];
            /* on the ring's faces every z; inside it only the two end cells */
            int64_t zs[2] = {lo[2], hi[2]};
            int nz = edge_xy ? 1 : (k == 0 ? 1 : 2);
            for (int q = 0; q < nz; ++q) {
                int64_t z0, z1;
                if (edge_xy) {
                    z0 = lo[2] < 0 ? 0 : lo[2];
                    z1 = hi[2] >= g->nc[2] ? g->nc[2] - 1 : hi[2];
                } else {
                    z0 = z1 = zs[q];
                    if (z0 < 0 || z0 >= g->nc[2])
                        continue;
                }
                if (z0 > z1)
                    continue;
                for (int64_t j = cs[z0]; j < cs[z1 + 1]; ++j) {
                    const double *rj = g->rec + 8 * j;
                    double dx = rj[0] - p[0], dy = rj[1] - p[1], dz = rj[2] - p[2];
                    double gap = sqrt(dx * dx + dy * dy + dz * dz) - rj[3];
                    if (pick) {
                        if (gap <= limit && g->pid[j] < *best)
                            *best = g->pid[j];
                    } else if (gap < *gmin) {
                        *gmin = gap;
                    }
                }
            }
        }
    }
}

/* nearest large sphere (smallest surface gap; gaps within tol of the smallest go to the lowest
 * index) of the points x[query[q]]; large: indices of the large spheres (nl >= 1), ascending.
 * out: (m,) original indices. Returns 0 or -1 (no memory). As _features._nearest_large. */
typedef struct {
    const grid_t *g;
    const double *x;
    const int64_t *query;
    double tol;
    int64_t q0, q1, kmax;
    int64_t *out;
} near_run_t;

static void *near_run(void *arg)
{
    const near_run_t *R = arg;
    const grid_t *g = R->g;
    for (int64_t q = R->q0; q < R->q1; ++q) {
        const double *p = R->x + 3 * R->query[q];
        int64_t ci[3];
        for (int a = 0; a < 3; ++a)
            ci[a] = cell_of(p[a], g->lo[a], g->inv_w, g->nc[a]);
        double gmin = INFINITY;
        int64_t k = 0;
        /* cells at ring distance >= k + 1 are >= k w away (up to the cell-assignment margin) */
        for (;; ++k) {
            ring_scan(g, ci, k, p, &gmin, 0, 0.0, NULL);
            if (k >= R->kmax || (double)k * g->w - g->margin - g->rmax > gmin + R->tol)
                break;
        }
        int64_t best = INT64_MAX;
        for (int64_t kk = 0; kk <= k; ++kk)
            ring_scan(g, ci, kk, p, &gmin, 1, gmin + R->tol, &best);
        R->out[q] = best;
    }
    return NULL;
}

int dn_nearest_large(int64_t n, const double *x, const double *r, int64_t nl,
                     const int64_t *large, int64_t m, const int64_t *query, double tol,
                     int64_t *out, int nthreads)
{
    (void)n;
    if (m == 0)
        return 0;
    grid_t g;
    double ext = 0.0, rmax = 0.0;
    {
        double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (int64_t i = 0; i < nl; ++i) {
            const double *p = x + 3 * large[i];
            for (int a = 0; a < 3; ++a) {
                if (p[a] < lo[a]) lo[a] = p[a];
                if (p[a] > hi[a]) hi[a] = p[a];
            }
            if (r[large[i]] > rmax) rmax = r[large[i]];
        }
        for (int a = 0; a < 3; ++a)
            if (hi[a] - lo[a] > ext) ext = hi[a] - lo[a];
    }
    /* cubes of about the spacing: a couple of spheres per cell */
    double spacing = nl > 1 ? ext / cbrt((double)nl) : rmax;
    arena_t A;
    arena_open(&A);
    if (grid_build(&g, x, r, large, nl, 0.5 * (spacing > rmax ? spacing : rmax), &A) != 0) {
        arena_close(&A);
        return -1;
    }
    int64_t kmax = g.nc[0] > g.nc[1] ? g.nc[0] : g.nc[1];
    kmax = kmax > g.nc[2] ? kmax : g.nc[2];
    /* queries are independent: each thread writes its own run of out */
    int T = n_threads_for(nthreads, m);
    near_run_t runs[64];
    pthread_t tid[64];
    int started[64];
    for (int t = 0; t < T; ++t) {
        near_run_t R0 = {&g, x, query, tol, m * t / T, m * (t + 1) / T, kmax, out};
        runs[t] = R0;
        started[t] = t > 0 && pthread_create(&tid[t], NULL, near_run, &runs[t]) == 0;
    }
    near_run(&runs[0]);
    for (int t = 1; t < T; ++t) {
        if (started[t])
            pthread_join(tid[t], NULL);
        else
            near_run(&runs[t]);
    }
    arena_close(&A);
    return 0;
}
