/* The latent models of an ensemble, forward and backward (ilpo.native.latent_forward and
 * latent_backward; ilpo.ensemble._EnsembleNet computes the same with torch).
 *
 * S seeds with batches of 32: torch's batched products run at a third of the core's peak on
 * these shapes, and every LeakyReLU, broadcast add and bias sum is another pass over all
 * seeds. Here one seed at a time goes through its layers while its weights and activations
 * stay in the cache, every product through kernels.h's register-blocked kernel (d @ W^T as
 * (W @ d^T)^T, as in update.c). The forward writes each LeakyReLU's output for the backward.
 *
 * Layers (LatentModel): encoder D -> H1 -> C, policy head C -> Z, embed Z -> C, gen_fc1 on
 * [leaky(code), leaky(embed(z))] -> G1 for every (row, z) pair, gen_fc2 G1 -> G2, gen_out
 * G2 -> D. Parameters in ilpo.ensemble's _NET_PARAMS order, weights (S, in, out), biases
 * (S, 1, out). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "kernels.h"

enum { W1, B1, W2, B2, WP, BP, WE, BE, WA, WB, BG, W3, B3, W4, B4, N_PARAMS };

struct dims {
    long S, B, D, H1, C, Z, G1, G2;
};

static void sizes(const struct dims *m, long size[N_PARAMS]) {
    const long s[N_PARAMS] = {m->D * m->H1, m->H1, m->H1 * m->C, m->C, m->C * m->Z, m->Z,
                              m->Z * m->C, m->C, m->C * m->G1, m->C * m->G1, m->G1,
                              m->G1 * m->G2, m->G2, m->G2 * m->D, m->D};
    memcpy(size, s, sizeof(s));
}

/* Saved per seed: a1 (B, H1), h (B, C), hz (Z, C), g1 (B Z, G1), g2 (B Z, G2) */
static long saved_size(const struct dims *m, int k) {
    const long s[5] = {m->B * m->H1, m->B * m->C, m->Z * m->C, m->B * m->Z * m->G1,
                       m->B * m->Z * m->G2};
    return s[k];
}

/* Forward of S latent models on states (S, B, D): logits (S, B, Z) and predicted deltas
 * out (S, B Z, D); saved[0..4] receive a1, h, hz, g1 and g2 for latent_backward.
 * Returns 0, or -1 when out of memory. */
int latent_forward(long S, long B, long D, long H1, long C, long Z, long G1, long G2,
                   const float *const *params, const float *states, float *const *saved,
                   float *logits, float *out) {
    const struct dims m = {S, B, D, H1, C, Z, G1, G2};
    long size[N_PARAMS];
    sizes(&m, size);
    float *buf = malloc((size_t)((B + Z) * G1) * sizeof(float));
    if (!buf) return -1;
    float *a = buf, *bz = a + B * G1;
    for (long s = 0; s < S; s++) {
        const float *p[N_PARAMS];
        for (int k = 0; k < N_PARAMS; k++) p[k] = params[k] + s * size[k];
        float *a1 = saved[0] + s * saved_size(&m, 0), *h = saved[1] + s * saved_size(&m, 1);
        float *hz = saved[2] + s * saved_size(&m, 2), *g1 = saved[3] + s * saved_size(&m, 3);
        float *g2 = saved[4] + s * saved_size(&m, 4);
        gemm(B, H1, D, states + s * B * D, D, 1, p[W1], H1, p[B1], a1, H1);
        leaky(a1, B * H1);
        gemm(B, C, H1, a1, H1, 1, p[W2], C, p[B2], h, C);
        leaky(h, B * C); /* leaky(state code): the input of both heads */
        gemm(B, Z, C, h, C, 1, p[WP], Z, p[BP], logits + s * B * Z, Z);
        for (long z = 0; z < Z; z++)
            for (long c = 0; c < C; c++) hz[z * C + c] = p[WE][z * C + c] + p[BE][c];
        leaky(hz, Z * C); /* embed(z) for all |Z| one-hots */
        gemm(B, G1, C, h, C, 1, p[WA], G1, NULL, a, G1);      /* gen_fc1's state block */
        gemm(Z, G1, C, hz, C, 1, p[WB], G1, p[BG], bz, G1);   /* its z block, with the bias */
        for (long i = 0; i < B; i++)
            for (long z = 0; z < Z; z++) {
                float *row = g1 + (i * Z + z) * G1;
                for (long o = 0; o < G1; o++) row[o] = a[i * G1 + o] + bz[z * G1 + o];
            }
        leaky(g1, B * Z * G1);
        gemm(B * Z, G2, G1, g1, G1, 1, p[W3], G2, p[B3], g2, G2);
        leaky(g2, B * Z * G2);
        gemm(B * Z, D, G2, g2, G2, 1, p[W4], D, p[B4], out + s * B * Z * D, D);
    }
    free(buf);
    return 0;
}

/* The gradients of latent_forward's outputs, given d_logits (S, B, Z) and d_out (S, B Z, D)
 * (either may be NULL: no loss reached it, and the parameters only it reaches are left as
 * they are), into grads (shapes as params). Returns 0, or -1 when out of memory. */
int latent_backward(long S, long B, long D, long H1, long C, long Z, long G1, long G2,
                    const float *const *params, const float *states, const float *const *saved,
                    const float *d_logits, const float *d_out, float *const *grads) {
    const struct dims m = {S, B, D, H1, C, Z, G1, G2};
    long size[N_PARAMS];
    sizes(&m, size);
    const long R = B * Z, ld = (R + 7) / 8 * 8, ldb = (B + 7) / 8 * 8, ldz = (Z + 7) / 8 * 8;
    long wide = H1 > C ? H1 : C; /* the widest layer: rows of the transposed gradients */
    wide = wide > G1 ? wide : G1;
    wide = wide > G2 ? wide : G2;
    wide = wide > D ? wide : D;
    wide = wide > Z ? wide : Z;
    const size_t floats = (size_t)(R * (G1 + G2) + B * (G1 + 2 * C + H1) + Z * G1 + 2 * wide * ld);
    float *buf = malloc(floats * sizeof(float));
    if (!buf) return -1;
    float *d_g1 = buf, *d_g2 = d_g1 + R * G1, *d_a = d_g2 + R * G2, *d_h = d_a + B * G1;
    float *d_x = d_h + B * C, *d_a1 = d_x + B * C, *d_b = d_a1 + B * H1, *dT = d_b + Z * G1;
    float *dinT = dT + wide * ld;
    for (long s = 0; s < S; s++) {
        const float *p[N_PARAMS];
        float *g[N_PARAMS];
        network(s, N_PARAMS, size, params, grads, p, g);
        const float *a1 = saved[0] + s * saved_size(&m, 0), *h = saved[1] + s * saved_size(&m, 1);
        const float *hz = saved[2] + s * saved_size(&m, 2);
        const float *g1 = saved[3] + s * saved_size(&m, 3);
        const float *g2 = saved[4] + s * saved_size(&m, 4);
        memset(d_h, 0, (size_t)(B * C) * sizeof(float));
        if (d_out) {
            const float *d = d_out + s * R * D;
            gemm(G2, D, R, g2, 1, G2, d, D, NULL, g[W4], D);
            column_sums(d, R, D, g[B4]);
            back_through(R, ld, G2, D, d, p[W4], dT, dinT, d_g2);
            leaky_back(d_g2, g2, R, G2, g[B3]);
            weight_grad(R, G1, G2, g1, d_g2, g[W3], dT);
            back_through(R, ld, G1, G2, d_g2, p[W3], dT, dinT, d_g1);
            leaky_back(d_g1, g1, R, G1, g[BG]); /* the bias is broadcast over all pairs */
            /* the broadcast add's two operands: sums over z (the state block), over rows (z) */
            memset(d_b, 0, (size_t)(Z * G1) * sizeof(float));
            for (long i = 0; i < B; i++) {
                float *da = d_a + i * G1;
                memcpy(da, d_g1 + i * Z * G1, (size_t)G1 * sizeof(float));
                for (long z = 1; z < Z; z++)
                    for (long o = 0; o < G1; o++) da[o] += d_g1[(i * Z + z) * G1 + o];
                for (long z = 0; z < Z; z++)
                    for (long o = 0; o < G1; o++) d_b[z * G1 + o] += d_g1[(i * Z + z) * G1 + o];
            }
            weight_grad(B, C, G1, h, d_a, g[WA], dT);
            gemm(C, G1, Z, hz, 1, C, d_b, G1, NULL, g[WB], G1);
            back_through(Z, ldz, C, G1, d_b, p[WB], dT, dinT, g[WE]);
            leaky_back(g[WE], hz, Z, C, g[BE]);
            back_through(B, ldb, C, G1, d_a, p[WA], dT, dinT, d_h);
        }
        if (d_logits) {
            const float *d = d_logits + s * B * Z;
            gemm(C, Z, B, h, 1, C, d, Z, NULL, g[WP], Z);
            column_sums(d, B, Z, g[BP]);
            back_through(B, ldb, C, Z, d, p[WP], dT, dinT, d_x);
            for (long i = 0; i < B * C; i++) d_h[i] += d_x[i];
        }
        leaky_back(d_h, h, B, C, g[B2]); /* the gradient of the state code */
        weight_grad(B, H1, C, a1, d_h, g[W2], dT);
        back_through(B, ldb, H1, C, d_h, p[W2], dT, dinT, d_a1);
        leaky_back(d_a1, a1, B, H1, g[B1]);
        gemm(D, H1, B, states + s * B * D, 1, D, d_a1, H1, NULL, g[W1], H1);
    }
    free(buf);
    return 0;
}
