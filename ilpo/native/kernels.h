/* Kernels shared by greedy.c and update.c (ilpo.native): a register-blocked matrix product
 * and the LeakyReLU, on 8-float vectors.
 *
 * IEEE float arithmetic without -ffast-math (products fused into FMAs where the CPU has them,
 * as a BLAS does); each output sums k = 0, 1, ...: results may round differently from torch's,
 * never systematically. */
#ifndef ILPO_NATIVE_KERNELS_H
#define ILPO_NATIVE_KERNELS_H

#include <stddef.h>
#include <string.h>

#define SLOPE 0.2f /* LeakyReLU's negative slope (ilpo.models.leaky) */

/* 8 floats, loaded and stored unaligned (GCC and Clang vector extensions: AVX's ymm registers
 * with -march=native on x86-64, pairs of SSE or NEON registers elsewhere) */
typedef float v8 __attribute__((vector_size(32), aligned(4)));
#define MR 6 /* output rows per tile */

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

/* The columns j .. j + 8 nv of C, all rows, a tile of MR rows after another. */
#define COLUMNS(nv)                                                                        \
    do {                                                                                   \
        const float *bj = bias ? bias + j : NULL;                                          \
        long i = 0;                                                                        \
        for (; i + MR <= M; i += MR)                                                       \
            tile(MR, nv, K, A + i * ars, ars, acs, B + j, ldb, bj, C + i * ldc + j, ldc);  \
        const float *ai = A + i * ars;                                                     \
        float *ci = C + i * ldc + j;                                                       \
        switch (M - i) {                                                                   \
        case 5: tile(5, nv, K, ai, ars, acs, B + j, ldb, bj, ci, ldc); break;              \
        case 4: tile(4, nv, K, ai, ars, acs, B + j, ldb, bj, ci, ldc); break;              \
        case 3: tile(3, nv, K, ai, ars, acs, B + j, ldb, bj, ci, ldc); break;              \
        case 2: tile(2, nv, K, ai, ars, acs, B + j, ldb, bj, ci, ldc); break;              \
        case 1: tile(1, nv, K, ai, ars, acs, B + j, ldb, bj, ci, ldc); break;              \
        }                                                                                  \
    } while (0)

/* C (M, N) = A (M, K) @ B (K, N) (+ bias (N)): A's element (i, k) at A[i * ars + k * acs], B
 * and C row-major with row strides ldb and ldc. Columns beyond the last multiple of 8 (a layer
 * of a few actions) go one by one. */
static void gemm(long M, long N, long K, const float *A, long ars, long acs, const float *B,
                 long ldb, const float *bias, float *C, long ldc) {
    long j = 0;
    /* one or two rows (a greedy step): wider tiles, for 8 independent sums in flight */
    for (; M == 1 && j + 64 <= N; j += 64)
        tile(1, 8, K, A, ars, acs, B + j, ldb, bias ? bias + j : NULL, C + j, ldc);
    for (; M == 2 && j + 32 <= N; j += 32)
        tile(2, 4, K, A, ars, acs, B + j, ldb, bias ? bias + j : NULL, C + j, ldc);
    for (; j + 16 <= N; j += 16) COLUMNS(2);
    for (; j + 8 <= N; j += 8) COLUMNS(1);
    for (; j < N; j++)
        for (long i = 0; i < M; i++) {
            float s = bias ? bias[j] : 0.0f;
            for (long k = 0; k < K; k++) s += A[i * ars + k * acs] * B[k * ldb + j];
            C[i * ldc + j] = s;
        }
}

typedef int v8i __attribute__((vector_size(32), aligned(4)));

/* where mask (a comparison's all-ones or zero lanes) then a else b, bit for bit */
static inline v8 pick(v8i mask, v8 a, v8 b) { return (v8)((mask & (v8i)a) | (~mask & (v8i)b)); }

static void leaky(float *x, long n) {
    const v8 zero = {0};
    long i = 0;
    for (; i + 8 <= n; i += 8) {
        const v8 v = *(v8 *)(x + i);
        *(v8 *)(x + i) = pick(v > zero, v, v * SLOPE);
    }
    for (; i < n; i++) x[i] = x[i] > 0.0f ? x[i] : x[i] * SLOPE;
}

#endif
