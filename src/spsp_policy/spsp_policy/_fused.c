/* The fused kernels of fused.py: entity embedding + masked attention pooling, forward and
 * backward; and further down, the beta-VAE's BiLSTM decoder with its L1 loss.
 *
 * For each observer row r and each entity j with mask[r, j]:
 *     z_j   = ReLU(W x_j + bias_j)                      (W: [H, F], passed transposed as Wt [F, H])
 *     pre_j = c_r + q_r . z_j,  s_j = pre_j > 0 ? pre_j : slope * pre_j
 *     alpha = softmax_j s over the masked-in entities   (all masked: alpha = 0)
 *     pooled_r = sum_j alpha_j z_j,  lse_r = log sum_j exp(s_j)
 * z_j lives in registers and a per-thread H-vector only: the [R, E, H] embedding that the plain
 * PyTorch form writes and reads several times is never stored, and the backward recomputes it.
 * Masked entities cost nothing. The file includes itself once per element type (float, double:
 * double serves gradcheck), so each kernel is written once.
 */
#ifndef SPSP_REAL

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif
#if defined(__AVX__)
#include <immintrin.h>
#endif

/* Vectors (GCC/Clang vector extensions) as wide as the target's registers: the compiler does
 * not vectorize the plain C form of these loops by itself, and wider vectors than the registers
 * would go through the stack. */
#if defined(__AVX512F__)
#define SPSP_VECTOR_BYTES 64
#elif defined(__AVX__)
#define SPSP_VECTOR_BYTES 32
#else
#define SPSP_VECTOR_BYTES 16
#endif

static int spsp_thread_id(void) {
#ifdef _OPENMP
    return omp_get_thread_num();
#else
    return 0;
#endif
}

int spsp_fused_openmp(void) {
#ifdef _OPENMP
    return 1;
#else
    return 0;
#endif
}

#define SPSP_REAL float
#define SPSP_INT int32_t
#define SPSP_SIGN INT32_MIN
#define SPSP_NAME(name) name##_f32
#define SPSP_EXP expf
#define SPSP_LOG logf
#define SPSP_POLY_EXP 1
#include __FILE__
#undef SPSP_POLY_EXP
#undef SPSP_REAL
#undef SPSP_INT
#undef SPSP_SIGN
#undef SPSP_NAME
#undef SPSP_EXP
#undef SPSP_LOG

#define SPSP_REAL double
#define SPSP_INT int64_t
#define SPSP_SIGN INT64_MIN
#define SPSP_NAME(name) name##_f64
#define SPSP_EXP exp
#define SPSP_LOG log
#define SPSP_POLY_EXP 0
#include __FILE__

#else /* the kernels, for one SPSP_REAL */

typedef SPSP_REAL SPSP_NAME(real);
typedef SPSP_REAL SPSP_NAME(vec)
    __attribute__((vector_size(SPSP_VECTOR_BYTES), aligned(sizeof(SPSP_REAL)), may_alias));
typedef SPSP_INT SPSP_NAME(ivec)
    __attribute__((vector_size(SPSP_VECTOR_BYTES), aligned(sizeof(SPSP_REAL))));
#define REAL SPSP_NAME(real)
#define VEC SPSP_NAME(vec)
#define IVEC SPSP_NAME(ivec)
#define L ((int64_t)(SPSP_VECTOR_BYTES / sizeof(REAL)))

/* unaligned loads and stores: the vector type is only aligned like one element */
static inline VEC SPSP_NAME(load)(const REAL *p) { return *(const VEC *)p; }

static inline void SPSP_NAME(store)(REAL *p, VEC v) { *(VEC *)p = v; }

static inline VEC SPSP_NAME(relu)(VEC v) { return (VEC)((IVEC)v & (v > 0)); }

static inline VEC SPSP_NAME(where_positive)(VEC z, VEC v) { return (VEC)((IVEC)v & (z > 0)); }

#define LOAD SPSP_NAME(load)
#define STORE SPSP_NAME(store)

/* the sum of the lanes, as a tree: a chain of L dependent adds would cost more than the dot */
static inline REAL SPSP_NAME(hsum)(VEC v) {
    REAL t[L];
    memcpy(t, &v, sizeof v);
    for (int w = L / 2; w > 0; w /= 2)
        for (int k = 0; k < w; k++) t[k] += t[k + w];
    return t[0];
}

/* z = ReLU(Wt^T x + b) (H entries), and q . z and (unless gz is NULL) g . z on the way: four
 * vectors of z at a time stay in registers over the F features. */
static inline void SPSP_NAME(embed)(const REAL *restrict x, int64_t F, const REAL *restrict Wt,
                                    const REAL *restrict b, int64_t H, REAL *restrict z,
                                    const REAL *restrict q, const REAL *restrict g, REAL *qz,
                                    REAL *gz) {
    VEC dq = {0}, dg = {0};
    int64_t h0 = 0;
    for (; h0 + 4 * L <= H; h0 += 4 * L) {
        VEC a0 = LOAD(b + h0), a1 = LOAD(b + h0 + L), a2 = LOAD(b + h0 + 2 * L),
            a3 = LOAD(b + h0 + 3 * L);
        const REAL *w = Wt + h0;
        for (int64_t f = 0; f < F; f++, w += H) {
            const REAL xf = x[f];
            a0 += LOAD(w) * xf;
            a1 += LOAD(w + L) * xf;
            a2 += LOAD(w + 2 * L) * xf;
            a3 += LOAD(w + 3 * L) * xf;
        }
        a0 = SPSP_NAME(relu)(a0);
        a1 = SPSP_NAME(relu)(a1);
        a2 = SPSP_NAME(relu)(a2);
        a3 = SPSP_NAME(relu)(a3);
        STORE(z + h0, a0);
        STORE(z + h0 + L, a1);
        STORE(z + h0 + 2 * L, a2);
        STORE(z + h0 + 3 * L, a3);
        dq += a0 * LOAD(q + h0) + a1 * LOAD(q + h0 + L) + a2 * LOAD(q + h0 + 2 * L) +
              a3 * LOAD(q + h0 + 3 * L);
        if (gz)
            dg += a0 * LOAD(g + h0) + a1 * LOAD(g + h0 + L) + a2 * LOAD(g + h0 + 2 * L) +
                  a3 * LOAD(g + h0 + 3 * L);
    }
    for (; h0 + L <= H; h0 += L) {
        VEC a0 = LOAD(b + h0);
        for (int64_t f = 0; f < F; f++) a0 += LOAD(Wt + f * H + h0) * x[f];
        a0 = SPSP_NAME(relu)(a0);
        STORE(z + h0, a0);
        dq += a0 * LOAD(q + h0);
        if (gz) dg += a0 * LOAD(g + h0);
    }
    REAL sq = SPSP_NAME(hsum)(dq), sg = gz ? SPSP_NAME(hsum)(dg) : 0;
    for (; h0 < H; h0++) {
        REAL acc = b[h0];
        for (int64_t f = 0; f < F; f++) acc += Wt[f * H + h0] * x[f];
        z[h0] = acc > 0 ? acc : 0;
        sq += z[h0] * q[h0];
        if (gz) sg += z[h0] * g[h0];
    }
    *qz = sq;
    if (gz) *gz = sg;
}

static inline REAL SPSP_NAME(dot)(const REAL *restrict a, const REAL *restrict b, int64_t H) {
    VEC acc = {0};
    int64_t h0 = 0;
    for (; h0 + L <= H; h0 += L) acc += LOAD(a + h0) * LOAD(b + h0);
    REAL sum = SPSP_NAME(hsum)(acc);
    for (; h0 < H; h0++) sum += a[h0] * b[h0];
    return sum;
}

/* pooled [R, H] and lse [R] (0 for rows with nothing to attend to). q_stride: H for one query
 * per row, 0 for one query shared by every row. c: per-row score offset, or NULL. Two passes
 * per row over a scratch of its z_j (E * H, in cache), so that no entity waits for the last. */
int SPSP_NAME(spsp_embed_attend_forward)(
    const REAL *x, const uint8_t *mask, const REAL *Wt, const REAL *bias, const REAL *q,
    int64_t q_stride, const REAL *c, double slope_, int64_t R, int64_t E, int64_t F, int64_t H,
    REAL *pooled, REAL *lse, int threads) {
    const REAL slope = (REAL)slope_;
    int failed = 0;
#pragma omp parallel num_threads(threads) if (threads > 1) reduction(| : failed)
    {
        REAL *Z = malloc(sizeof(REAL) * (size_t)(E * H + 2 * E + 1));
        REAL *score = Z + E * H, *p = score + E;
        failed = Z == NULL;
#pragma omp for schedule(static)
        for (int64_t r = 0; r < R; r++) {
            if (failed) continue;
            const REAL *qr = q + r * q_stride;
            const REAL cr = c ? c[r] : 0;
            REAL *out = pooled + r * H;
            int64_t k = 0;
            REAL m = -INFINITY;
            for (int64_t j = 0; j < E; j++) {
                if (!mask[r * E + j]) continue;
                REAL qz;
                SPSP_NAME(embed)(x + (r * E + j) * F, F, Wt, bias + j * H, H, Z + k * H, qr, qr,
                                 &qz, NULL);
                const REAL pre = cr + qz;
                score[k] = pre > 0 ? pre : slope * pre;
                m = score[k] > m ? score[k] : m;
                k++;
            }
            if (k == 0) {
                for (int64_t h = 0; h < H; h++) out[h] = 0;
                lse[r] = 0;
                continue;
            }
            REAL l = 0;
            for (int64_t i = 0; i < k; i++) l += p[i] = SPSP_EXP(score[i] - m);
            const REAL inv = 1 / l;
            for (int64_t i = 0; i < k; i++) p[i] *= inv;
            lse[r] = m + SPSP_LOG(l);
            int64_t h0 = 0;
            for (; h0 + 4 * L <= H; h0 += 4 * L) {
                VEC a0 = {0}, a1 = {0}, a2 = {0}, a3 = {0};
                for (int64_t i = 0; i < k; i++) {
                    const REAL *zi = Z + i * H + h0;
                    a0 += LOAD(zi) * p[i];
                    a1 += LOAD(zi + L) * p[i];
                    a2 += LOAD(zi + 2 * L) * p[i];
                    a3 += LOAD(zi + 3 * L) * p[i];
                }
                STORE(out + h0, a0);
                STORE(out + h0 + L, a1);
                STORE(out + h0 + 2 * L, a2);
                STORE(out + h0 + 3 * L, a3);
            }
            for (; h0 < H; h0++) {
                REAL acc = 0;
                for (int64_t i = 0; i < k; i++) acc += Z[i * H + h0] * p[i];
                out[h0] = acc;
            }
        }
        free(Z);
    }
    return failed;
}

/* acc[h] += sum_i w[i * w_stride] * Y[i * H + h] over k rows of Y: a [1, k] x [k, H] product,
 * four vectors of acc in registers over the rows. */
static inline void SPSP_NAME(accumulate)(REAL *restrict acc, const REAL *restrict w,
                                         int64_t w_stride, const REAL *restrict Y, int64_t k,
                                         int64_t H) {
    int64_t h0 = 0;
    for (; h0 + 4 * L <= H; h0 += 4 * L) {
        VEC a0 = LOAD(acc + h0), a1 = LOAD(acc + h0 + L), a2 = LOAD(acc + h0 + 2 * L),
            a3 = LOAD(acc + h0 + 3 * L);
        for (int64_t i = 0; i < k; i++) {
            const REAL *y = Y + i * H + h0;
            const REAL wi = w[i * w_stride];
            a0 += LOAD(y) * wi;
            a1 += LOAD(y + L) * wi;
            a2 += LOAD(y + 2 * L) * wi;
            a3 += LOAD(y + 3 * L) * wi;
        }
        STORE(acc + h0, a0);
        STORE(acc + h0 + L, a1);
        STORE(acc + h0 + 2 * L, a2);
        STORE(acc + h0 + 3 * L, a3);
    }
    for (; h0 < H; h0++) {
        REAL a = acc[h0];
        for (int64_t i = 0; i < k; i++) a += w[i * w_stride] * Y[i * H + h0];
        acc[h0] = a;
    }
}

/* Gradients from grad [R, H] of pooled. Each thread t accumulates into its own slice of
 * dWt_ws [threads, F, H] and dbias_ws [threads, E, H] (zeroed by the caller), and of dq
 * [threads, H] for a shared query; a per-row query gets its gradient in dq [R, H]. dc [R] or
 * NULL. The embedding is recomputed; alpha comes back from lse. Per row: a pass over the
 * entities for z_j and dL/d(pre-ReLU) u_j, kept in scratch, then the sums over j of u_j x_j^T
 * and dpre_j z_j with the accumulators in registers. */
int SPSP_NAME(spsp_embed_attend_backward)(
    const REAL *x, const uint8_t *mask, const REAL *Wt, const REAL *bias, const REAL *q,
    int64_t q_stride, const REAL *c, double slope_, int64_t R, int64_t E, int64_t F, int64_t H,
    const REAL *pooled, const REAL *lse, const REAL *grad, REAL *dWt_ws, REAL *dbias_ws,
    REAL *dq, REAL *dc, int threads) {
    const REAL slope = (REAL)slope_;
    int failed = 0;
#pragma omp parallel num_threads(threads) if (threads > 1) reduction(| : failed)
    {
        const int t = spsp_thread_id();
        REAL *restrict dWt = dWt_ws + (int64_t)t * F * H;
        REAL *restrict dbias = dbias_ws + (int64_t)t * E * H;
        REAL *Z = malloc(sizeof(REAL) * (size_t)(2 * E * H + E * F + E + 1));
        REAL *U = Z + E * H, *X = U + E * H, *dpre = X + E * F;
        failed = Z == NULL;
#pragma omp for schedule(static)
        for (int64_t r = 0; r < R; r++) {
            if (failed) continue;
            const REAL *qr = q + r * q_stride;
            const REAL cr = c ? c[r] : 0;
            const REAL *g = grad + r * H;
            REAL *dqr = q_stride ? dq + r * H : dq + (int64_t)t * H;
            if (q_stride)
                for (int64_t h = 0; h < H; h++) dqr[h] = 0;
            /* sum_k alpha_k (g . z_k) = g . pooled: the softmax backward needs no second pass */
            const REAL D = SPSP_NAME(dot)(g, pooled + r * H, H);
            REAL dcr = 0;
            int64_t k = 0;
            for (int64_t j = 0; j < E; j++) {
                if (!mask[r * E + j]) continue;
                const REAL *xj = x + (r * E + j) * F;
                REAL *z = Z + k * H, *u = U + k * H;
                REAL qz, gz;
                SPSP_NAME(embed)(xj, F, Wt, bias + j * H, H, z, qr, g, &qz, &gz);
                const REAL pre = cr + qz;
                const REAL s = pre > 0 ? pre : slope * pre;
                const REAL a = SPSP_EXP(s - lse[r]);
                const REAL ds = a * (gz - D);
                const REAL dp = pre > 0 ? ds : slope * ds;
                dcr += dp;
                REAL *restrict db = dbias + j * H;
                int64_t h0 = 0;
                for (; h0 + L <= H; h0 += L) {
                    const VEC dz = LOAD(g + h0) * a + LOAD(qr + h0) * dp;
                    const VEC du = SPSP_NAME(where_positive)(LOAD(z + h0), dz);
                    STORE(u + h0, du);
                    STORE(db + h0, LOAD(db + h0) + du);
                }
                for (; h0 < H; h0++) {
                    u[h0] = z[h0] > 0 ? a * g[h0] + dp * qr[h0] : 0;
                    db[h0] += u[h0];
                }
                memcpy(X + k * F, xj, sizeof(REAL) * (size_t)F);
                dpre[k] = dp;
                k++;
            }
            for (int64_t f = 0; f < F; f++) SPSP_NAME(accumulate)(dWt + f * H, X + f, F, U, k, H);
            SPSP_NAME(accumulate)(dqr, dpre, 1, Z, k, H);
            if (dc) dc[r] = dcr;
        }
        free(Z);
    }
    return failed;
}

/* ---- the beta-VAE decoder: BiLSTM over a constant input, then L1 to the entities ----------
 *
 * For each agent p (one row): both LSTM directions read z_p at each of T positions (PyTorch's
 * gate order i, f, g, o; b = b_ih + b_hh), the reconstruction is W_rec [h_fwd(t), h_rev(t)] +
 * b_rec, and the row adds sum_t mask(t) sum_f |recon(t, f) - target(t, f)| to the loss. With
 * gradients wanted, the same pass back-propagates through time (the loss is a sum, so its
 * gradient is known up to the one upstream scale, applied in fused.py): nothing is recomputed
 * and no [P, T, 4H] tensor leaves the cache. The input projection W_ih z + b is computed once
 * per row and direction, not once per position. */

#if SPSP_POLY_EXP
/* exp(x) for x <= 0 on a vector (Cephes' expf: 2^n times a degree-6 polynomial, about 1 ulp),
 * because a scalar libm call per gate would cost more than the recurrence's matrix products;
 * below -87.3 it returns exp(-87.3), about 1e-38. */
static inline VEC SPSP_NAME(vexp_neg)(VEC x) {
    const IVEC low = x < (REAL)-87.3;
    x = (VEC)(((IVEC)x & ~low) | ((IVEC)((VEC){0} + (REAL)-87.3) & low));
    const VEC n = (x * (REAL)1.44269504088896341 + (REAL)12582912.0) - (REAL)12582912.0;
    VEC r = x - n * (REAL)0.693359375;
    r = r - n * (REAL)-2.12194440e-4;
    VEC y = r * (REAL)1.9875691500e-4 + (REAL)1.3981999507e-3;
    y = y * r + (REAL)8.3334519073e-3;
    y = y * r + (REAL)4.1665795894e-2;
    y = y * r + (REAL)1.6666665459e-1;
    y = y * r + (REAL)5.0000001201e-1;
    y = y * (r * r) + r + 1;
    const IVEC scale = (__builtin_convertvector(n, IVEC) + 127) << 23;
    return y * (VEC)scale;
}
#else
static inline VEC SPSP_NAME(vexp_neg)(VEC x) {
    for (int k = 0; k < L; k++) x[k] = SPSP_EXP(x[k]);
    return x;
}
#endif

/* 1 / x: a hardware estimate and one Newton step (float, x86), else a division, which at one
 * per gate vector would be a good part of the recurrence's time. */
static inline VEC SPSP_NAME(vrecip)(VEC x) {
#if SPSP_POLY_EXP && defined(__AVX512F__)
    const VEC r = (VEC)_mm512_rcp14_ps((__m512)x);
    return r * (2 - x * r);
#elif SPSP_POLY_EXP && defined(__AVX__)
    const VEC r = (VEC)_mm256_rcp_ps((__m256)x);
    return r * (2 - x * r);
#else
    return 1 / x;
#endif
}

static inline VEC SPSP_NAME(vabs)(VEC x) { return (VEC)((IVEC)x & ~((IVEC){0} + SPSP_SIGN)); }
static inline IVEC SPSP_NAME(vsign)(VEC x) { return (IVEC)x & ((IVEC){0} + SPSP_SIGN); }

/* sigmoid and tanh through exp(-|x|), which never overflows: sigmoid(-|x|) = e / (1 + e). */
static inline VEC SPSP_NAME(vsigmoid)(VEC x) {
    const VEC e = SPSP_NAME(vexp_neg)(-SPSP_NAME(vabs)(x));
    const VEC s = SPSP_NAME(vrecip)(1 + e), neg = e * s, pos = 1 - neg;
    const IVEC negative = x < 0;
    return (VEC)(((IVEC)neg & negative) | ((IVEC)pos & ~negative));
}

static inline VEC SPSP_NAME(vtanh)(VEC x) {
    const VEC e = SPSP_NAME(vexp_neg)(-2 * SPSP_NAME(vabs)(x));
    const VEC t = (1 - e) * SPSP_NAME(vrecip)(1 + e); /* tanh |x| */
    return (VEC)((IVEC)t | SPSP_NAME(vsign)(x));
}

static inline REAL SPSP_NAME(sigmoid)(REAL x) { return 1 / (1 + SPSP_EXP(-x)); }
static inline REAL SPSP_NAME(tanh_)(REAL x) { return 2 / (1 + SPSP_EXP(-2 * x)) - 1; }

/* The decoder runs SPSP_ROWS agents in lockstep: one agent's recurrence is a chain of
 * dependent steps, each waiting for the last (latency-bound), while a block of rows makes each
 * step a small matrix product [rows, H] x [H, 4H] with independent accumulators. Buffers of a
 * block are [T, SPSP_ROWS, ...]. */
#ifndef SPSP_ROWS
#define SPSP_ROWS 8 /* a multiple of 4 */
#endif
#define RB SPSP_ROWS

/* pre[rb, 0:G] = xg[rb] + sum_i h[rb, i] WhhT[i, 0:G]: four rows by two gate vectors. */
static inline void SPSP_NAME(block_gates)(REAL *restrict pre, const REAL *restrict xg,
                                          const REAL *restrict WhhT, const REAL *restrict h,
                                          int64_t H, int64_t G) {
    for (int r0 = 0; r0 < RB; r0 += 4) {
        int64_t g0 = 0;
        for (; g0 + 2 * L <= G; g0 += 2 * L) {
            VEC a[4][2];
            for (int r = 0; r < 4; r++) {
                a[r][0] = LOAD(xg + (r0 + r) * G + g0);
                a[r][1] = LOAD(xg + (r0 + r) * G + g0 + L);
            }
            for (int64_t i = 0; i < H; i++) {
                const VEC w0 = LOAD(WhhT + i * G + g0), w1 = LOAD(WhhT + i * G + g0 + L);
                for (int r = 0; r < 4; r++) {
                    const REAL hv = h[(r0 + r) * H + i];
                    a[r][0] += w0 * hv;
                    a[r][1] += w1 * hv;
                }
            }
            for (int r = 0; r < 4; r++) {
                STORE(pre + (r0 + r) * G + g0, a[r][0]);
                STORE(pre + (r0 + r) * G + g0 + L, a[r][1]);
            }
        }
        for (; g0 < G; g0++)
            for (int r = 0; r < 4; r++) {
                REAL acc = xg[(r0 + r) * G + g0];
                for (int64_t i = 0; i < H; i++) acc += WhhT[i * G + g0] * h[(r0 + r) * H + i];
                pre[(r0 + r) * G + g0] = acc;
            }
    }
}

/* out[rb, 0:H] = sum_g dp[rb, g] Whh[g, 0:H]: four rows by two hidden vectors. */
static inline void SPSP_NAME(block_hidden)(REAL *restrict out, const REAL *restrict dp,
                                           const REAL *restrict Whh, int64_t H, int64_t G) {
    for (int r0 = 0; r0 < RB; r0 += 4) {
        int64_t i0 = 0;
        for (; i0 + 2 * L <= H; i0 += 2 * L) {
            VEC a[4][2] = {{{0}}};
            for (int64_t g = 0; g < G; g++) {
                const VEC w0 = LOAD(Whh + g * H + i0), w1 = LOAD(Whh + g * H + i0 + L);
                for (int r = 0; r < 4; r++) {
                    const REAL d = dp[(r0 + r) * G + g];
                    a[r][0] += w0 * d;
                    a[r][1] += w1 * d;
                }
            }
            for (int r = 0; r < 4; r++) {
                STORE(out + (r0 + r) * H + i0, a[r][0]);
                STORE(out + (r0 + r) * H + i0 + L, a[r][1]);
            }
        }
        for (; i0 + L <= H; i0 += L) {
            VEC a[4] = {{0}};
            for (int64_t g = 0; g < G; g++) {
                const VEC w = LOAD(Whh + g * H + i0);
                for (int r = 0; r < 4; r++) a[r] += w * dp[(r0 + r) * G + g];
            }
            for (int r = 0; r < 4; r++) STORE(out + (r0 + r) * H + i0, a[r]);
        }
        for (; i0 < H; i0++)
            for (int r = 0; r < 4; r++) {
                REAL acc = 0;
                for (int64_t g = 0; g < G; g++) acc += Whh[g * H + i0] * dp[(r0 + r) * G + g];
                out[(r0 + r) * H + i0] = acc;
            }
    }
}

/* dW[g, 0:H] += sum_q dp[q, g] h[q + delta, 0:H] over rows q in [t0, t1): eight gates at a
 * time. */
static inline void SPSP_NAME(outer_accumulate)(REAL *restrict dW, const REAL *restrict dp,
                                               const REAL *restrict h, int64_t t0, int64_t t1,
                                               int64_t delta, int64_t H, int64_t G) {
    int64_t i0 = 0;
    for (; i0 + L <= H; i0 += L) {
        int64_t g0 = 0;
        for (; g0 + 8 <= G; g0 += 8) {
            VEC a[8];
            for (int v = 0; v < 8; v++) a[v] = LOAD(dW + (g0 + v) * H + i0);
            for (int64_t t = t0; t < t1; t++) {
                const VEC hv = LOAD(h + (t + delta) * H + i0);
                const REAL *d = dp + t * G + g0;
                for (int v = 0; v < 8; v++) a[v] += hv * d[v];
            }
            for (int v = 0; v < 8; v++) STORE(dW + (g0 + v) * H + i0, a[v]);
        }
        for (; g0 < G; g0++) {
            VEC a = LOAD(dW + g0 * H + i0);
            for (int64_t t = t0; t < t1; t++) a += LOAD(h + (t + delta) * H + i0) * dp[t * G + g0];
            STORE(dW + g0 * H + i0, a);
        }
    }
    for (; i0 < H; i0++)
        for (int64_t g = 0; g < G; g++) {
            REAL a = dW[g * H + i0];
            for (int64_t t = t0; t < t1; t++) a += dp[t * G + g] * h[(t + delta) * H + i0];
            dW[g * H + i0] = a;
        }
}

/* The gates' nonlinearities and the cell update of one row: a [4H] pre-activations in, the
 * activations i, f, g, o out in their place; c = f c_prev + i g (c_prev NULL: zero), tc =
 * tanh(c), h = o tc. */
static inline void SPSP_NAME(cell_forward)(REAL *restrict a, const REAL *restrict cp,
                                           REAL *restrict ct, REAL *restrict tct,
                                           REAL *restrict ht, int64_t H) {
    int64_t k0 = 0;
    for (; k0 + L <= H; k0 += L) {
        const VEC i = SPSP_NAME(vsigmoid)(LOAD(a + k0)), f = SPSP_NAME(vsigmoid)(LOAD(a + H + k0)),
                  g = SPSP_NAME(vtanh)(LOAD(a + 2 * H + k0)),
                  o = SPSP_NAME(vsigmoid)(LOAD(a + 3 * H + k0));
        const VEC cv = cp ? f * LOAD(cp + k0) + i * g : i * g;
        const VEC tcv = SPSP_NAME(vtanh)(cv);
        STORE(a + k0, i);
        STORE(a + H + k0, f);
        STORE(a + 2 * H + k0, g);
        STORE(a + 3 * H + k0, o);
        STORE(ct + k0, cv);
        STORE(tct + k0, tcv);
        STORE(ht + k0, o * tcv);
    }
    for (; k0 < H; k0++) {
        const REAL i = SPSP_NAME(sigmoid)(a[k0]), f = SPSP_NAME(sigmoid)(a[H + k0]),
                   g = SPSP_NAME(tanh_)(a[2 * H + k0]), o = SPSP_NAME(sigmoid)(a[3 * H + k0]);
        const REAL cv = cp ? f * cp[k0] + i * g : i * g;
        a[k0] = i;
        a[H + k0] = f;
        a[2 * H + k0] = g;
        a[3 * H + k0] = o;
        ct[k0] = cv;
        tct[k0] = SPSP_NAME(tanh_)(cv);
        ht[k0] = o * tct[k0];
    }
}

/* Its backward: from dh (of h) and dc (of c, from the next position; updated to that of c_prev)
 * to d [4H], the gradient of the pre-activations. */
static inline void SPSP_NAME(cell_backward)(const REAL *restrict a, const REAL *restrict cp,
                                            const REAL *restrict tct, const REAL *restrict dht,
                                            REAL *restrict dc, REAL *restrict d, int64_t H) {
    int64_t k0 = 0;
    for (; k0 + L <= H; k0 += L) {
        const VEC i = LOAD(a + k0), f = LOAD(a + H + k0), g = LOAD(a + 2 * H + k0),
                  o = LOAD(a + 3 * H + k0), tcv = LOAD(tct + k0), dhv = LOAD(dht + k0);
        const VEC dcv = LOAD(dc + k0) + dhv * o * (1 - tcv * tcv);
        const VEC cpv = cp ? LOAD(cp + k0) : (VEC){0};
        STORE(d + k0, dcv * g * i * (1 - i));
        STORE(d + H + k0, dcv * cpv * f * (1 - f));
        STORE(d + 2 * H + k0, dcv * i * (1 - g * g));
        STORE(d + 3 * H + k0, dhv * tcv * o * (1 - o));
        STORE(dc + k0, dcv * f);
    }
    for (; k0 < H; k0++) {
        const REAL i = a[k0], f = a[H + k0], g = a[2 * H + k0], o = a[3 * H + k0];
        const REAL dcv = dc[k0] + dht[k0] * o * (1 - tct[k0] * tct[k0]);
        const REAL cpv = cp ? cp[k0] : 0;
        d[k0] = dcv * g * i * (1 - i);
        d[H + k0] = dcv * cpv * f * (1 - f);
        d[2 * H + k0] = dcv * i * (1 - g * g);
        d[3 * H + k0] = dht[k0] * tct[k0] * o * (1 - o);
        dc[k0] = dcv * f;
    }
}

/* One LSTM direction of a block over T positions (reverse: from T - 1 down), stored by position:
 * act [T, RB, 4H] (i, f, g, o), c, tc = tanh(c), h [T, RB, H]; xg [RB, 4H] = W_ih z + b. */
static void SPSP_NAME(lstm_forward)(const REAL *restrict xg, const REAL *restrict WhhT, int64_t T,
                                    int64_t H, int reverse, REAL *restrict act, REAL *restrict c,
                                    REAL *restrict tc, REAL *restrict h) {
    const int64_t G = 4 * H;
    for (int64_t s = 0; s < T; s++) {
        const int64_t t = reverse ? T - 1 - s : s, prev = reverse ? t + 1 : t - 1;
        REAL *a = act + t * RB * G;
        if (s == 0)
            memcpy(a, xg, sizeof(REAL) * (size_t)(RB * G));
        else
            SPSP_NAME(block_gates)(a, xg, WhhT, h + prev * RB * H, H, G);
        for (int rb = 0; rb < RB; rb++) {
            const int64_t q = t * RB + rb;
            SPSP_NAME(cell_forward)(a + rb * G, s == 0 ? NULL : c + (prev * RB + rb) * H,
                                    c + q * H, tc + q * H, h + q * H, H);
        }
    }
}

/* Back-propagation through time for one direction of a block, from dh [T, RB, H] (the
 * reconstruction's gradient by position; overwritten): dp [T, RB, 4H], the gradient of the
 * pre-activations, and dxg [RB, 4H], its sum over positions (the input is the same at every
 * position). dc and tmp: [RB, H] scratch. */
static void SPSP_NAME(lstm_backward)(const REAL *restrict Whh, int64_t T, int64_t H, int reverse,
                                     const REAL *restrict act, const REAL *restrict c,
                                     const REAL *restrict tc, REAL *restrict dh,
                                     REAL *restrict dp, REAL *restrict dxg, REAL *restrict dc,
                                     REAL *restrict tmp) {
    const int64_t G = 4 * H;
    for (int64_t k = 0; k < RB * G; k++) dxg[k] = 0;
    for (int64_t k = 0; k < RB * H; k++) dc[k] = 0;
    for (int64_t s = T - 1; s >= 0; s--) {
        const int64_t t = reverse ? T - 1 - s : s, prev = reverse ? t + 1 : t - 1;
        for (int rb = 0; rb < RB; rb++) {
            const int64_t q = t * RB + rb;
            SPSP_NAME(cell_backward)(act + q * G, s == 0 ? NULL : c + (prev * RB + rb) * H,
                                     tc + q * H, dh + q * H, dc + rb * H, dp + q * G, H);
        }
        const REAL *d = dp + t * RB * G;
        int64_t k0 = 0;
        for (; k0 + L <= RB * G; k0 += L) STORE(dxg + k0, LOAD(dxg + k0) + LOAD(d + k0));
        for (; k0 < RB * G; k0++) dxg[k0] += d[k0];
        if (s > 0) { /* into h of the previous position */
            SPSP_NAME(block_hidden)(tmp, d, Whh, H, G);
            REAL *dprev = dh + prev * RB * H;
            for (int64_t k = 0; k < RB * H; k++) dprev[k] += tmp[k];
        }
    }
}

/* loss_ws [threads] (double): each thread's sum over its rows of the masked L1. With dxg
 * non-NULL, also the gradients of that sum: dxg [P, 2, 4H] (of W_ih z + b per row and direction,
 * from which fused.py gets those of z, W_ih and b by matrix products), and per thread
 * dWhh_ws [threads, 2, 4H, H], dWrec_ws [threads, F, 2H], dbrec_ws [threads, F], zeroed by
 * the caller. Weights: W_ih [2, 4H, K], WhhT [2, H, 4H] (W_hh transposed, for the forward),
 * Whh [2, 4H, H], b [2, 4H], W_rec [F, 2H], b_rec [F]. Rows past P in the last block are
 * zero and masked out: they add nothing. */
int SPSP_NAME(spsp_vae_l1)(const REAL *z, const REAL *target, const uint8_t *mask,
                           const REAL *Wih, const REAL *WhhT, const REAL *Whh, const REAL *b,
                           const REAL *Wrec, const REAL *brec, int64_t P, int64_t T, int64_t K,
                           int64_t H, int64_t F, double *loss_ws, REAL *dxg, REAL *dWhh_ws,
                           REAL *dWrec_ws, REAL *dbrec_ws, int threads) {
    const int64_t G = 4 * H, blocks = (P + RB - 1) / RB;
    int failed = 0;
#pragma omp parallel num_threads(threads) if (threads > 1) reduction(| : failed)
    {
        const int th = spsp_thread_id();
        /* per direction: act, dp [T, RB, G]; c, tc, h, dh [T, RB, H]; xg [RB, G]. Then dc, tmp
         * [RB, H]; the block's h of both directions transposed [2, H, Q] (Q: T * RB rounded up
         * to whole vectors) and recon, its gradient [F, Q]: so that the reconstruction is
         * vector FMAs over (position, row), not a horizontal sum per position and feature. */
        const int64_t Q = (T * RB + L - 1) / L * L;
        const int64_t per_dir = T * RB * (2 * G + 4 * H) + RB * G;
        const int64_t size = 2 * per_dir + 2 * RB * H + 2 * H * Q + 2 * F * Q + RB * K;
        REAL *work = malloc(sizeof(REAL) * (size_t)size);
        failed = work == NULL;
        double loss = 0;
        REAL *dWrec = dWrec_ws ? dWrec_ws + (int64_t)th * F * 2 * H : NULL;
        REAL *dbrec = dbrec_ws ? dbrec_ws + (int64_t)th * F : NULL;
#pragma omp for schedule(static)
        for (int64_t blk = 0; blk < blocks; blk++) {
            if (failed) continue;
            const int64_t r0 = blk * RB, rows = P - r0 < RB ? P - r0 : RB;
            REAL *dc = work + 2 * per_dir, *tmp = dc + RB * H, *ht = tmp + RB * H;
            REAL *rec = ht + 2 * H * Q, *drec = rec + F * Q, *zb = drec + F * Q;
            for (int64_t k = 0; k < RB * K; k++) zb[k] = k < rows * K ? z[r0 * K + k] : 0;
            for (int d = 0; d < 2; d++) {
                REAL *act = work + d * per_dir, *c = act + 2 * T * RB * G, *tc = c + T * RB * H,
                     *h = tc + T * RB * H, *xg = h + 2 * T * RB * H;
                const REAL *wih = Wih + d * G * K, *bd = b + d * G;
                for (int rb = 0; rb < RB; rb++)
                    for (int64_t g = 0; g < G; g++) {
                        REAL acc = bd[g];
                        for (int64_t k = 0; k < K; k++) acc += wih[g * K + k] * zb[rb * K + k];
                        xg[rb * G + g] = acc;
                    }
                SPSP_NAME(lstm_forward)(xg, WhhT + d * H * G, T, H, d, act, c, tc, h);
                REAL *htd = ht + d * H * Q;
                for (int64_t q = 0; q < T * RB; q++)
                    for (int64_t k = 0; k < H; k++) htd[k * Q + q] = h[q * H + k];
                for (int64_t k = 0; k < H; k++)
                    for (int64_t q = T * RB; q < Q; q++) htd[k * Q + q] = 0;
            }
            for (int64_t f = 0; f < F; f++) {
                const REAL *w = Wrec + f * 2 * H;
                for (int64_t q0 = 0; q0 < Q; q0 += L) {
                    VEC acc = (VEC){0} + brec[f];
                    for (int64_t k = 0; k < 2 * H; k++) acc += LOAD(ht + k * Q + q0) * w[k];
                    STORE(rec + f * Q + q0, acc);
                }
            }
            for (int64_t k = 0; k < F * Q; k++) drec[k] = 0;
            for (int64_t rb = 0; rb < rows; rb++) {
                const REAL *tg = target + (r0 + rb) * T * F;
                const uint8_t *mr = mask + (r0 + rb) * T;
                for (int64_t t = 0; t < T; t++) {
                    if (!mr[t]) continue;
                    for (int64_t f = 0; f < F; f++) {
                        const REAL diff = rec[f * Q + t * RB + rb] - tg[t * F + f];
                        loss += diff > 0 ? diff : -diff;
                        drec[f * Q + t * RB + rb] = (REAL)((diff > 0) - (diff < 0)); /* sign */
                    }
                }
            }
            if (!dxg) continue;
            for (int d = 0; d < 2; d++) {
                REAL *act = work + d * per_dir, *dp = act + T * RB * G, *c = dp + T * RB * G,
                     *tc = c + T * RB * H, *h = tc + T * RB * H, *dh = h + T * RB * H,
                     *xg = dh + T * RB * H;
                for (int64_t q = 0; q < T * RB; q++) {
                    REAL *e = dh + q * H;
                    for (int64_t k = 0; k < H; k++) e[k] = 0;
                    for (int64_t f = 0; f < F; f++) {
                        const REAL v = drec[f * Q + q];
                        if (v == 0) continue;
                        const REAL *w = Wrec + f * 2 * H + d * H;
                        REAL *dw = dWrec + f * 2 * H + d * H;
                        const REAL *hq = h + q * H;
                        for (int64_t k = 0; k < H; k++) {
                            e[k] += v * w[k];
                            dw[k] += v * hq[k];
                        }
                        if (d == 0) dbrec[f] += v;
                    }
                }
                /* xg is spent: it takes the gradient of W_ih z + b */
                SPSP_NAME(lstm_backward)(Whh + d * G * H, T, H, d, act, c, tc, dh, dp, xg, dc, tmp);
                for (int64_t rb = 0; rb < rows; rb++)
                    memcpy(dxg + ((r0 + rb) * 2 + d) * G, xg + rb * G, sizeof(REAL) * (size_t)G);
                REAL *dW = dWhh_ws + ((int64_t)th * 2 + d) * G * H;
                if (d == 0)
                    SPSP_NAME(outer_accumulate)(dW, dp, h, RB, T * RB, -RB, H, G);
                else
                    SPSP_NAME(outer_accumulate)(dW, dp, h, 0, (T - 1) * RB, RB, H, G);
            }
        }
        loss_ws[th] = loss;
        free(work);
    }
    return failed;
}

#undef RB
#undef LOAD
#undef STORE
#undef L
#undef IVEC
#undef VEC
#undef REAL
#endif
