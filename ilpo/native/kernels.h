/* Kernels shared by greedy.c, update.c and latent.c (ilpo.native): a register-blocked matrix
 * product, transposes, the LeakyReLU and its gradient, on 8-float vectors.
 *
 * IEEE float arithmetic without -ffast-math (products fused into FMAs where the CPU has them,
 * as a BLAS does); each output sums k = 0, 1, ...: results may round differently from torch's,
 * never systematically. */
#ifndef ILPO_NATIVE_KERNELS_H
#define ILPO_NATIVE_KERNELS_H

#include <stddef.h>
#include <string.h>

/* LeakyReLU's negative slope: ilpo.native compiles the sources with -DLEAKY_SLOPE from
 * ilpo.networks.vector.LEAKY_SLOPE, its one definition */
#ifndef LEAKY_SLOPE
#error "compile with -DLEAKY_SLOPE=<slope>f (ilpo.native does)"
#endif
#define SLOPE LEAKY_SLOPE

/* 8 floats, loaded and stored unaligned (GCC and Clang vector extensions: AVX's ymm registers
 * with -march=native on x86-64, pairs of SSE or NEON registers elsewhere) */
typedef float v8 __attribute__((vector_size(32), aligned(4)));
#define MR 6 /* output rows per tile */

#pragma GCC diagnostic ignored "-Wunused-function" /* each file uses some of these */

/* C[0:mr, 0:8 nv] = A[0:mr, 0:K] @ B[0:K, 0:8 nv] (+ bias[0:8 nv]); A's element (i, k) lies at
 * A[i * ars + k * acs]. Inlined with constant mr and nv, the accumulators live in registers. */
static inline __attribute__((always_inline)) void tile(const int mr, const int nv, long K,
                                                       const float *A, long ars, long acs,
                                                       const float *B, long ldb,
                                                       const float *bias, float *C, long ldc) {
    v8 c[MR][8];
    for (int r = 0; r < mr; r++)
        for (int v = 0; v < nv; v++) c[r][v] = bias ? *(const v8 *)(bias + 8 * v) : (v8){0};
    for (long k = 0; k < K; k++) {
        v8 b[8];
        for (int v = 0; v < nv; v++) b[v] = *(const v8 *)(B + k * ldb + 8 * v);
        const float *a = A + k * acs;
        for (int r = 0; r < mr; r++)
            for (int v = 0; v < nv; v++) c[r][v] += a[r * ars] * b[v];
    }
    for (int r = 0; r < mr; r++)
        for (int v = 0; v < nv; v++) *(v8 *)(C + r * ldc + 8 * v) = c[r][v];
}

/* tile() specialised, one function per shape: tiles[v][r] takes r rows (1 .. MR) and 8 (v + 1)
 * columns, wide[r] one or two rows of 64 and 32 columns (8 sums in flight each) */
typedef void tile_fn(long K, const float *A, long ars, long acs, const float *B, long ldb,
                     const float *bias, float *C, long ldc);
#define TILE(mr, nv)                                                                       \
    static void tile_##mr##x##nv(long K, const float *A, long ars, long acs, const float *B, \
                                 long ldb, const float *bias, float *C, long ldc) {        \
        tile(mr, nv, K, A, ars, acs, B, ldb, bias, C, ldc);                                \
    }
TILE(1, 1) TILE(2, 1) TILE(3, 1) TILE(4, 1) TILE(5, 1) TILE(6, 1)
TILE(1, 2) TILE(2, 2) TILE(3, 2) TILE(4, 2) TILE(5, 2) TILE(6, 2)
TILE(1, 8) TILE(2, 4)
static tile_fn *const tiles[2][MR + 1] = {
    {NULL, tile_1x1, tile_2x1, tile_3x1, tile_4x1, tile_5x1, tile_6x1},
    {NULL, tile_1x2, tile_2x2, tile_3x2, tile_4x2, tile_5x2, tile_6x2},
};
static tile_fn *const wide[3] = {NULL, tile_1x8, tile_2x4};

static void gemm(long M, long N, long K, const float *A, long ars, long acs, const float *B,
                 long ldb, const float *bias, float *C, long ldc);

#define NARROW_MAX 256 /* longest side that narrow() takes through its stack buffers */

/* gemm's last n < 8 columns (a layer of a few actions, latents or state dimensions). Where A's
 * rows are contiguous, each output is a dot product over k in vectors, with those columns of B
 * copied to rows first; where A is X^T for a row-major X, C^T = B^T @ X through gemm's tiles;
 * else one by one. */
static void narrow(long M, long n, long K, const float *A, long ars, long acs, const float *B,
                   long ldb, const float *bias, float *C, long ldc) {
    float buf[8 * NARROW_MAX];
    if (acs == 1 && K <= NARROW_MAX) {
        for (long j = 0; j < n; j++)
            for (long k = 0; k < K; k++) buf[j * K + k] = B[k * ldb + j];
        for (long i = 0; i < M; i++) {
            const float *a = A + i * ars;
            v8 acc[8];
            long k = 0;
            for (long j = 0; j < n; j++) acc[j] = (v8){0};
            for (; k + 8 <= K; k += 8) {
                const v8 x = *(const v8 *)(a + k);
                for (long j = 0; j < n; j++) acc[j] += x * *(const v8 *)(buf + j * K + k);
            }
            for (long j = 0; j < n; j++) {
                const v8 v = acc[j];
                float s = ((v[0] + v[4]) + (v[1] + v[5])) + ((v[2] + v[6]) + (v[3] + v[7]));
                for (long t = k; t < K; t++) s += a[t] * buf[j * K + t];
                C[i * ldc + j] = bias ? bias[j] + s : s;
            }
        }
        return;
    }
    if (ars == 1 && M >= 8 && M <= NARROW_MAX) {
        gemm(n, M, K, B, 1, ldb, A, acs, NULL, buf, M);
        for (long i = 0; i < M; i++)
            for (long j = 0; j < n; j++) {
                const float s = buf[j * M + i];
                C[i * ldc + j] = bias ? bias[j] + s : s;
            }
        return;
    }
    for (long j = 0; j < n; j++)
        for (long i = 0; i < M; i++) {
            float s = bias ? bias[j] : 0.0f;
            for (long k = 0; k < K; k++) s += A[i * ars + k * acs] * B[k * ldb + j];
            C[i * ldc + j] = s;
        }
}

/* C (M, N) = A (M, K) @ B (K, N) (+ bias (N)): A's element (i, k) at A[i * ars + k * acs], B
 * and C row-major with row strides ldb and ldc. The larger operand is read once: a panel of B
 * stays in L1 while every row tile of A passes (x @ W), or a row tile of A while every panel
 * of B passes (W @ d^T, with many more rows than columns). */
static void gemm(long M, long N, long K, const float *A, long ars, long acs, const float *B,
                 long ldb, const float *bias, float *C, long ldc) {
    const long n8 = N - N % 8;
    long j = 0;
    if (M > N && M > 2) { /* row tiles outer */
        for (long i = 0; i < M; i += MR) {
            tile_fn *const *row = tiles[1], *const *last = tiles[0];
            const long mr = M - i < MR ? M - i : MR;
            for (j = 0; j + 16 <= n8; j += 16)
                row[mr](K, A + i * ars, ars, acs, B + j, ldb, bias ? bias + j : NULL,
                        C + i * ldc + j, ldc);
            if (j < n8)
                last[mr](K, A + i * ars, ars, acs, B + j, ldb, bias ? bias + j : NULL,
                         C + i * ldc + j, ldc);
        }
        j = n8;
    }
    for (; M >= 1 && M <= 2 && j + 64 / M <= N; j += 64 / M) /* one or two rows: a greedy step */
        wide[M](K, A, ars, acs, B + j, ldb, bias ? bias + j : NULL, C + j, ldc);
    for (; j + 8 <= n8; ) { /* column panels outer */
        const int v = j + 16 <= n8;
        for (long i = 0; i < M; i += MR)
            tiles[v][M - i < MR ? M - i : MR](K, A + i * ars, ars, acs, B + j, ldb,
                                              bias ? bias + j : NULL, C + i * ldc + j, ldc);
        j += 8 * (v + 1);
    }
    if (j < N) narrow(M, N - j, K, A, ars, acs, B + j, ldb, bias ? bias + j : NULL, C + j, ldc);
}

typedef int v8i __attribute__((vector_size(32), aligned(4)));

/* where mask (a comparison's all-ones or zero lanes) then a else b, bit for bit */
static inline v8 pick(v8i mask, v8 a, v8 b) { return (v8)((mask & (v8i)a) | (~mask & (v8i)b)); }

static inline void leaky(float *x, long n) {
    const v8 zero = {0};
    long i = 0;
    for (; i + 8 <= n; i += 8) {
        const v8 v = *(v8 *)(x + i);
        *(v8 *)(x + i) = pick(v > zero, v, v * SLOPE);
    }
    for (; i < n; i++) x[i] = x[i] > 0.0f ? x[i] : x[i] * SLOPE;
}

/* dst (cols, rows) = src (rows, cols)^T, row strides lds and ldd: 8 x 8 blocks in registers
 * (eight loads, 24 shuffles, eight stores), the edges one by one */
static inline void transpose(const float *src, long rows, long cols, long lds, float *dst,
                             long ldd) {
    long r = 0;
#if defined(__has_builtin)
#if __has_builtin(__builtin_shufflevector)
#define SHUF __builtin_shufflevector
    for (; r + 8 <= rows; r += 8)
        for (long c = 0; c + 8 <= cols; c += 8) {
            v8 x[8], t[8], u[8];
            for (int i = 0; i < 8; i++) x[i] = *(const v8 *)(src + (r + i) * lds + c);
            for (int i = 0; i < 8; i += 2) {
                t[i] = SHUF(x[i], x[i + 1], 0, 8, 1, 9, 4, 12, 5, 13);
                t[i + 1] = SHUF(x[i], x[i + 1], 2, 10, 3, 11, 6, 14, 7, 15);
            }
            for (int i = 0; i < 8; i += 4)
                for (int j = 0; j < 2; j++) {
                    u[i + 2 * j] = SHUF(t[i + j], t[i + j + 2], 0, 1, 8, 9, 4, 5, 12, 13);
                    u[i + 2 * j + 1] = SHUF(t[i + j], t[i + j + 2], 2, 3, 10, 11, 6, 7, 14, 15);
                }
            for (int i = 0; i < 4; i++) {
                *(v8 *)(dst + (c + i) * ldd + r) = SHUF(u[i], u[i + 4], 0, 1, 2, 3, 8, 9, 10, 11);
                *(v8 *)(dst + (c + i + 4) * ldd + r) =
                    SHUF(u[i], u[i + 4], 4, 5, 6, 7, 12, 13, 14, 15);
            }
        }
    /* the columns right of the last full block, for the rows done in blocks */
    for (long c = cols - cols % 8; c < cols; c++)
        for (long i = 0; i < r; i++) dst[c * ldd + i] = src[i * lds + c];
#endif
#endif
    for (; r < rows; r++)
        for (long c = 0; c < cols; c++) dst[c * ldd + r] = src[r * lds + c];
}

/* din (B, I) = d (B, O) @ W (I, O)^T, the gradient into a layer from the one above it, computed
 * as (W @ d^T)^T: the product's kernel reads d^T by rows. dT and dinT: scratch of O and I rows
 * of ld >= B floats, a multiple of 8 so that the kernel takes every column in vectors (the
 * columns from B on are never read back). */
static inline void back_through(long B, long ld, long I, long O, const float *d,
                                const float *W, float *dT, float *dinT, float *din) {
    transpose(d, B, O, O, dT, ld);
    /* fewer than 8 rows (one per latent): narrow()'s dot products, not a padded vector */
    gemm(I, B < 8 ? B : ld, O, W, O, 1, dT, ld, NULL, dinT, ld);
    transpose(dinT, I, B, ld, din, I);
}

/* gW (I, O) = X (R, I)^T @ d (R, O), a layer's weight gradient from its input X and output
 * gradient d. X is transposed into scratch (I x R floats) first: read in place, each of the
 * kernel's broadcasts would walk down a column of X, a new cache line at every row. */
static inline void weight_grad(long R, long I, long O, const float *X, const float *d,
                               float *gW, float *scratch) {
    transpose(X, R, I, I, scratch, R);
    gemm(I, O, R, scratch, R, 1, d, O, NULL, gW, O);
}

/* out (W) = the sum of the rows of d (R, W), row 0 first: a bias's gradient */
static inline void column_sums(const float *d, long R, long W, float *out) {
    memset(out, 0, (size_t)W * sizeof(float));
    for (long i = 0; i < R; i++)
        for (long w = 0; w < W; w++) out[w] += d[i * W + w];
}

/* p[k] and g[k] = network n's slices of the stacked params[k] and grads[k] (size[k] floats
 * each), for k < count */
static inline void network(long n, int count, const long *size, const float *const *params,
                           float *const *grads, const float **p, float **g) {
    for (int k = 0; k < count; k++) {
        p[k] = params[k] + n * size[k];
        g[k] = grads[k] + n * size[k];
    }
}

/* d (R, W) *= LeakyReLU'(out) where out (R, W) is the LeakyReLU's output (same sign as its
 * input); bias_grad (W) = the sum of d's rows, row 0 first. */
static inline void leaky_back(float *d, const float *out, long R, long W,
                              float *bias_grad) {
    const v8 zero = {0}, one = zero + 1.0f, slope = zero + SLOPE;
    memset(bias_grad, 0, (size_t)W * sizeof(float));
    for (long i = 0; i < R; i++) {
        float *di = d + i * W;
        const float *oi = out + i * W;
        long w = 0;
        for (; w + 8 <= W; w += 8) {
            const v8 g = *(v8 *)(di + w) * pick(*(const v8 *)(oi + w) > zero, one, slope);
            *(v8 *)(di + w) = g;
            *(v8 *)(bias_grad + w) += g;
        }
        for (; w < W; w++) {
            di[w] *= oi[w] > 0.0f ? 1.0f : SLOPE;
            bias_grad[w] += di[w];
        }
    }
}

#endif
