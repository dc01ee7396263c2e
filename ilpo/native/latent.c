/* The latent models of an ensemble: forward (ilpo.native.latent_forward) and one training
 * step's losses and gradients (ilpo.native.latent_step); ilpo.training.ensemble computes the same with
 * torch where these do not take a pass.
 *
 * S seeds with batches of 32: torch's batched products run at a third of the core's peak on
 * these shapes, and every LeakyReLU, broadcast add, bias sum and loss term is another pass
 * over all seeds. Here one seed at a time goes through its forward, its losses and its
 * backward while its weights and activations stay in the cache, every product through
 * kernels.h's register-blocked kernel (d @ W^T as (W @ d^T)^T, as in update.c).
 *
 * Layers (LatentModel): encoder D -> H1 -> C, policy head C -> Z, embed Z -> C, gen_fc1 on
 * [leaky(code), leaky(embed(z))] -> G1 for every (row, z) pair, gen_fc2 G1 -> G2, gen_out
 * G2 -> D. Parameters in LatentModel.named_parameters() order, weights (S, in, out), biases
 * (S, 1, out). */
#include <math.h>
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

/* One seed's activations: each LeakyReLU's output (what the backward needs) and gen_fc1's
 * two blocks before their broadcast add. */
struct acts {
    float *a1, *h, *hz, *g1, *g2, *a, *bz;
};

static long acts_floats(const struct dims *m) {
    const long R = m->B * m->Z;
    return m->B * (m->H1 + m->C + m->G1) + m->Z * (m->C + m->G1) + R * (m->G1 + m->G2);
}

static struct acts acts_in(const struct dims *m, float *buf) {
    struct acts t;
    t.a1 = buf;
    t.h = t.a1 + m->B * m->H1;
    t.hz = t.h + m->B * m->C;
    t.g1 = t.hz + m->Z * m->C;
    t.g2 = t.g1 + m->B * m->Z * m->G1;
    t.a = t.g2 + m->B * m->Z * m->G2;
    t.bz = t.a + m->B * m->G1;
    return t;
}

/* One seed: states x (B, D) -> logits (B, Z) and predicted deltas out (B Z, D) */
static void forward_one(const struct dims *m, const float *const *p, const float *x,
                        const struct acts *t, float *logits, float *out) {
    const long B = m->B, D = m->D, H1 = m->H1, C = m->C, Z = m->Z, G1 = m->G1, G2 = m->G2;
    gemm(B, H1, D, x, D, 1, p[W1], H1, p[B1], t->a1, H1);
    leaky(t->a1, B * H1);
    gemm(B, C, H1, t->a1, H1, 1, p[W2], C, p[B2], t->h, C);
    leaky(t->h, B * C); /* leaky(state code): the input of both heads */
    gemm(B, Z, C, t->h, C, 1, p[WP], Z, p[BP], logits, Z);
    for (long z = 0; z < Z; z++)
        for (long c = 0; c < C; c++) t->hz[z * C + c] = p[WE][z * C + c] + p[BE][c];
    leaky(t->hz, Z * C); /* embed(z) for all |Z| one-hots */
    gemm(B, G1, C, t->h, C, 1, p[WA], G1, NULL, t->a, G1);     /* gen_fc1's state block */
    gemm(Z, G1, C, t->hz, C, 1, p[WB], G1, p[BG], t->bz, G1);  /* its z block, with the bias */
    for (long i = 0; i < B; i++)
        for (long z = 0; z < Z; z++) {
            float *row = t->g1 + (i * Z + z) * G1;
            for (long o = 0; o < G1; o++) row[o] = t->a[i * G1 + o] + t->bz[z * G1 + o];
        }
    leaky(t->g1, B * Z * G1);
    gemm(B * Z, G2, G1, t->g1, G1, 1, p[W3], G2, p[B3], t->g2, G2);
    leaky(t->g2, B * Z * G2);
    gemm(B * Z, D, G2, t->g2, G2, 1, p[W4], D, p[B4], out, D);
}

/* Forward of S latent models on states (S, B, D): logits (S, B, Z) and predicted deltas
 * out (S, B Z, D). Returns 0, or -1 when out of memory. */
int latent_forward(long S, long B, long D, long H1, long C, long Z, long G1, long G2,
                   const float *const *params, const float *states, float *logits,
                   float *out) {
    const struct dims m = {S, B, D, H1, C, Z, G1, G2};
    long size[N_PARAMS];
    sizes(&m, size);
    float *buf = malloc((size_t)acts_floats(&m) * sizeof(float));
    if (!buf) return -1;
    const struct acts t = acts_in(&m, buf);
    for (long s = 0; s < S; s++) {
        const float *p[N_PARAMS];
        for (int k = 0; k < N_PARAMS; k++) p[k] = params[k] + s * size[k];
        forward_one(&m, p, states + s * B * D, &t, logits + s * B * Z, out + s * B * Z * D);
    }
    free(buf);
    return 0;
}

/* One seed's objective c_min L_min + c_exp L_exp + c_pre L_pre (ilpo.losses: Eqs. 5, 6, 9;
 * Eq. 10 is c_pre = 1 - e/N) on its batch: logits (B, Z), predictions out (B Z, D), deltas
 * (B, D) and, with c_pre, the cluster labels (B). Writes the policy's probs (B, Z), the
 * min's winners (B), the gradients d_logits (B, Z) and d_out (B Z, D), and loss = (L_min,
 * L_exp, the dynamics and policy terms of L_pre), batch means. */
static void objective_one(long B, long Z, long D, const float *logits, const float *out,
                          const float *delta, const int64_t *labels, const double *c,
                          float *probs, int64_t *winners, float *d_logits, float *d_out,
                          float *r, float *dp, double loss[4]) {
    const float scale = 2.0f / (float)B; /* d/dx of a batch mean of squares */
    const float c_min = (float)c[0], c_exp = (float)c[1], c_pre = (float)c[2];
    double l_min = 0, l_exp = 0, l_dyn = 0, l_pol = 0;
    for (long i = 0; i < B; i++) {
        const float *x = logits + i * Z, *o = out + i * Z * D, *y = delta + i * D;
        float *p = probs + i * Z;
        float top = x[0], sum = 0;
        for (long z = 1; z < Z; z++) top = x[z] > top ? x[z] : top;
        for (long z = 0; z < Z; z++) sum += p[z] = expf(x[z] - top);
        for (long z = 0; z < Z; z++) p[z] /= sum;
        /* Eq. 5: only the best mode (the first at a tie, as torch's min) */
        long win = 0;
        float best = INFINITY;
        for (long z = 0; z < Z; z++) {
            float e = 0;
            for (long k = 0; k < D; k++) e += (o[z * D + k] - y[k]) * (o[z * D + k] - y[k]);
            if (z == 0 || e < best || (isnan(e) && !isnan(best))) /* a NaN wins, as in torch */
                best = e, win = z;
        }
        winners[i] = win;
        l_min += best;
        /* Eq. 6: the residual of the policy's expected prediction (G held fixed) */
        for (long k = 0; k < D; k++) {
            float expected = 0;
            for (long z = 0; z < Z; z++) expected += p[z] * o[z * D + k];
            r[k] = y[k] - expected;
            l_exp += r[k] * r[k];
        }
        const long label = labels ? labels[i] : -1;
        for (long z = 0; z < Z; z++) {
            const float picked = c_min * (z == win) + c_pre * (z == label);
            float dot = 0;
            for (long k = 0; k < D; k++) {
                const float e = o[z * D + k] - y[k];
                d_out[(i * Z + z) * D + k] = scale * picked * e;
                dot += r[k] * o[z * D + k];
                if (z == label) l_dyn += e * e; /* Eq. 9's dynamics term */
            }
            dp[z] = -scale * c_exp * dot;
            if (labels) { /* Eq. 9's policy term, ||one_hot(z^1) - pi||^2 */
                const float miss = (z == label) - p[z];
                l_pol += miss * miss;
                dp[z] -= scale * c_pre * miss;
            }
        }
        float pdp = 0; /* back through the softmax */
        for (long z = 0; z < Z; z++) pdp += p[z] * dp[z];
        for (long z = 0; z < Z; z++) d_logits[i * Z + z] = p[z] * (dp[z] - pdp);
    }
    loss[0] = l_min / B, loss[1] = l_exp / B, loss[2] = l_dyn / B, loss[3] = l_pol / B;
}

/* The widest layer: the rows of backward_one's transposed gradients */
static long widest(const struct dims *m) {
    const long w[6] = {m->H1, m->C, m->G1, m->G2, m->D, m->Z};
    long wide = 0;
    for (int k = 0; k < 6; k++) wide = w[k] > wide ? w[k] : wide;
    return wide;
}

static long backward_floats(const struct dims *m) {
    const long R = m->B * m->Z, ld = (R + 7) / 8 * 8;
    return R * (m->G1 + m->G2) + m->B * (m->G1 + 2 * m->C + m->H1) + m->Z * m->G1 +
           2 * widest(m) * ld;
}

/* One seed's gradients g (shapes as p) from those of its outputs, d_logits (B, Z) and d_out
 * (B Z, D); buf: scratch of backward_floats(). */
static void backward_one(const struct dims *m, const float *const *p, float *const *g,
                         const float *x, const struct acts *t, const float *d_logits,
                         const float *d_out, float *buf) {
    const long B = m->B, D = m->D, H1 = m->H1, C = m->C, Z = m->Z, G1 = m->G1, G2 = m->G2;
    const long R = B * Z, ld = (R + 7) / 8 * 8, ldb = (B + 7) / 8 * 8, ldz = (Z + 7) / 8 * 8;
    float *d_g1 = buf, *d_g2 = d_g1 + R * G1, *d_a = d_g2 + R * G2, *d_h = d_a + B * G1;
    float *d_x = d_h + B * C, *d_a1 = d_x + B * C, *d_b = d_a1 + B * H1, *dT = d_b + Z * G1;
    float *dinT = dT + widest(m) * ld;
    gemm(G2, D, R, t->g2, 1, G2, d_out, D, NULL, g[W4], D);
    column_sums(d_out, R, D, g[B4]);
    back_through(R, ld, G2, D, d_out, p[W4], dT, dinT, d_g2);
    leaky_back(d_g2, t->g2, R, G2, g[B3]);
    weight_grad(R, G1, G2, t->g1, d_g2, g[W3], dT);
    back_through(R, ld, G1, G2, d_g2, p[W3], dT, dinT, d_g1);
    leaky_back(d_g1, t->g1, R, G1, g[BG]); /* the bias is broadcast over all pairs */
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
    weight_grad(B, C, G1, t->h, d_a, g[WA], dT);
    gemm(C, G1, Z, t->hz, 1, C, d_b, G1, NULL, g[WB], G1);
    back_through(Z, ldz, C, G1, d_b, p[WB], dT, dinT, g[WE]);
    leaky_back(g[WE], t->hz, Z, C, g[BE]);
    back_through(B, ldb, C, G1, d_a, p[WA], dT, dinT, d_h);
    gemm(C, Z, B, t->h, 1, C, d_logits, Z, NULL, g[WP], Z);
    column_sums(d_logits, B, Z, g[BP]);
    back_through(B, ldb, C, Z, d_logits, p[WP], dT, dinT, d_x);
    for (long i = 0; i < B * C; i++) d_h[i] += d_x[i];
    leaky_back(d_h, t->h, B, C, g[B2]); /* the gradient of the state code */
    weight_grad(B, H1, C, t->a1, d_h, g[W2], dT);
    back_through(B, ldb, H1, C, d_h, p[W2], dT, dinT, d_a1);
    leaky_back(d_a1, t->a1, B, H1, g[B1]);
    gemm(D, H1, B, x, 1, D, d_a1, H1, NULL, g[W1], H1);
}

/* One training step of S latent models, seed by seed: the forward on states (S, B, D), the
 * objective (objective_one, coefficients c[3], labels (S, B) or NULL) against deltas
 * (S, B, D), and the backward into grads (shapes as params; every element written). Also
 * writes logits and probs (S, B, Z), predictions out (S, B Z, D), winners (S, B) and losses
 * (S, 4). Returns 0, or -1 when out of memory. */
int latent_step(long S, long B, long D, long H1, long C, long Z, long G1, long G2,
                const float *const *params, const float *states, const float *deltas,
                const int64_t *labels, const double *c, float *const *grads, float *logits,
                float *probs, float *out, int64_t *winners, double *losses) {
    const struct dims m = {S, B, D, H1, C, Z, G1, G2};
    long size[N_PARAMS];
    sizes(&m, size);
    const long R = B * Z, act = acts_floats(&m), back = backward_floats(&m);
    float *buf = malloc((size_t)(act + back + R * D + B * Z + D + Z) * sizeof(float));
    if (!buf) return -1;
    const struct acts t = acts_in(&m, buf);
    float *d_out = buf + act + back, *d_logits = d_out + R * D, *r = d_logits + B * Z;
    float *dp = r + D;
    for (long s = 0; s < S; s++) {
        const float *p[N_PARAMS];
        float *g[N_PARAMS];
        network(s, N_PARAMS, size, params, grads, p, g);
        const float *x = states + s * B * D;
        float *o = out + s * R * D;
        forward_one(&m, p, x, &t, logits + s * B * Z, o);
        objective_one(B, Z, D, logits + s * B * Z, o, deltas + s * B * D,
                      labels ? labels + s * B : NULL, c, probs + s * B * Z, winners + s * B,
                      d_logits, d_out, r, dp, losses + 4 * s);
        backward_one(&m, p, g, x, &t, d_logits, d_out, buf + act);
    }
    free(buf);
    return 0;
}
