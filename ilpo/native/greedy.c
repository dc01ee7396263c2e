/* Greedy actions of stacked action remapping networks, a few rows each (ilpo.native).
 *
 * Stacked weights are (N, in, out) row-major and biases (N, 1, out), as ilpo.networks.stacked
 * keeps them. With one row per network a batched GEMM packs each weight matrix before using it
 * once; these loops stream each matrix once for all rows of its network instead. IEEE float
 * arithmetic without -ffast-math (products fused into FMAs where the CPU has them, as a BLAS
 * does): sums run k = 0, 1, ... per output, which may round differently from a BLAS, never
 * systematically. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "kernels.h"

/* y (R, O) = x (R, K) @ W (K, O) + b (O) */
static void dense(const float *x, long R, long K, const float *W, const float *b, long O,
                  float *y) {
    gemm(R, O, K, x, K, 1, W, O, b, y, O);
}

/* torch.argmax's choice: the first maximum, or the first NaN */
static int64_t argmax(const float *v, long n) {
    int64_t best = 0;
    for (long i = 0; i < n; i++) {
        if (isnan(v[i])) return i;
        if (v[i] > v[best]) best = i;
    }
    return best;
}

/* a = argmax_a ARN(s, z) of N action remapping networks, R rows each (ArnStack.__call__):
 * h = leaky(enc2(leaky(enc1(s)))), x = leaky(fc1(h) + t_z), logits = out(leaky(fc2(x))), where
 * t_z is fc1's z block applied to leaky(embed(z)): row z of ``table`` (N, Z, H3), a stack's
 * ArnStack.z_table(), or, where table is NULL, computed from the embedding's weights ``zw``
 * (N, Z, H2) and ``zb`` (N, 1, H2) and fc1's z block ``wz`` for each row. fc1's weight is
 * (N, 2 H2, H3), its rows [state code | embed(z)]: ``w3`` points at the first block, ``wz``
 * at the second (so both step 2 H2 H3 floats from network to network).
 * Returns 0, or -1 when out of memory. */
int arn_greedy(long N, long R, long D, long H1, long H2, long H3, long H4, long A, long Z,
               const float *states, const int64_t *latents, const float *w1, const float *b1,
               const float *w2, const float *b2, const float *w3, const float *b3,
               const float *table, const float *zw, const float *zb, const float *wz,
               const float *w4, const float *b4, const float *w5, const float *b5,
               int64_t *actions) {
    float *a = malloc((size_t)(R * (H1 + 2 * H2 + 2 * H3 + H4 + A)) * sizeof(float));
    if (!a) return -1;
    float *h = a + R * H1, *x = h + R * H2, *v = x + R * H3, *logits = v + R * H4;
    float *hz = logits + R * A, *t = hz + H2;
    for (long n = 0; n < N; n++) {
        dense(states + n * R * D, R, D, w1 + n * D * H1, b1 + n * H1, H1, a);
        leaky(a, R * H1);
        dense(a, R, H1, w2 + n * H1 * H2, b2 + n * H2, H2, h);
        leaky(h, R * H2);
        dense(h, R, H2, w3 + n * 2 * H2 * H3, b3 + n * H3, H3, x);
        for (long r = 0; r < R; r++) {
            const int64_t z = latents[n * R + r];
            const float *row = t;
            if (table) {
                row = table + (n * Z + z) * H3;
            } else {
                for (long k = 0; k < H2; k++) hz[k] = zw[(n * Z + z) * H2 + k] + zb[n * H2 + k];
                leaky(hz, H2);
                gemm(1, H3, H2, hz, H2, 1, wz + n * 2 * H2 * H3, H3, NULL, t, H3);
            }
            for (long o = 0; o < H3; o++) x[r * H3 + o] += row[o];
        }
        leaky(x, R * H3);
        dense(x, R, H3, w4 + n * H3 * H4, b4 + n * H4, H4, v);
        leaky(v, R * H4);
        dense(v, R, H4, w5 + n * H4 * A, b5 + n * A, A, logits);
        for (long r = 0; r < R; r++) actions[n * R + r] = argmax(logits + r * A, A);
    }
    free(a);
    return 0;
}
