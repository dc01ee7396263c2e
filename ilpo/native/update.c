/* Losses and gradients of stacked action remapping networks on their replay batches
 * (ilpo.native.arn_loss_grads; ArnStack.loss_and_grads computes the same with torch's autograd).
 *
 * 300 ARNs with batches of 32 rows: torch's batched products pack each network's operands for
 * products of 32 x 128 x 256 and run them one network after the other, reaching a third of the
 * core's peak, and every LeakyReLU, bias and transpose is another pass over all 300 networks.
 * Here one network at a time goes forward and backward while its weights and activations stay
 * in the core's cache, every product through kernels.h's register-blocked kernel: x @ W and
 * x^T @ d directly (A read through strides), d @ W^T as (W @ d^T)^T, with d transposed before
 * and the result after (passes over batch x width values, against the product's batch x width
 * x fan-in). */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "kernels.h"

/* Parameters (and their gradients) of one ArnStack, in this order: stacked weights (N, in, out)
 * and biases (N, 1, out), as ilpo.native passes them; WZ and W3 point at the z and state
 * row blocks of fc1's (N, 2 H2, H3) weight (and its gradient's). */
enum { W1, B1, W2, B2, ZW, ZB, WZ, W3, B3, W4, B4, W5, B5, N_PARAMS };

/* For each of N networks n, its batch of B rows (states (N, B, D), actions and latents (N, B)):
 * losses[n] = the mean cross-entropy of softmax(ARN_n(s, z)) on the actions, and the gradient
 * of losses[n] with respect to network n's parameters, written into grads (shapes as params).
 * Layers: D -> H1 -> H2 (state code), embed: Z -> H2, fc1: [code | embed] -> H3, fc2: H3 -> H4,
 * out: H4 -> A. Returns 0, or -1 when out of memory. */
int arn_loss_grads(long N, long B, long D, long H1, long H2, long H3, long H4, long A, long Z,
                   const float *const *params, float *const *grads, const float *states,
                   const int64_t *actions, const int64_t *latents, float *losses) {
    const long per_row = 2 * H1 + 2 * H2 + 2 * H3 + 2 * H4 + A;
    const long ld = (B + 7) / 8 * 8, ldz = (Z + 7) / 8 * 8; /* d^T's row strides */
    long wide = H1 > H2 ? H1 : H2; /* the widest layer: rows of d^T */
    wide = wide > H3 ? wide : H3;
    wide = wide > H4 ? wide : H4;
    wide = wide > A ? wide : A;
    const long transposed = wide * (ld > ldz ? ld : ldz);
    const size_t floats = (size_t)(B * per_row + Z * H2 + 2 * Z * H3 + 2 * transposed);
    float *buf = calloc(floats, sizeof(float));
    if (!buf) return -1;
    float *a1 = buf, *hs = a1 + B * H1, *u = hs + B * H2, *v = u + B * H3, *d = v + B * H4;
    float *dv = d + B * A, *du = dv + B * H4, *dhs = du + B * H3, *da1 = dhs + B * H2;
    float *hz = da1 + B * H1, *zt = hz + Z * H2, *dtab = zt + Z * H3, *dT = dtab + Z * H3;
    float *dinT = dT + transposed;
    /* WZ and W3 are the two row blocks of one (2 H2, H3) weight per network */
    const long size[N_PARAMS] = {D * H1, H1, H1 * H2, H2, Z * H2, H2, 2 * H2 * H3,
                                 2 * H2 * H3, H3, H3 * H4, H4, H4 * A, A};
    for (long n = 0; n < N; n++) {
        const float *p[N_PARAMS];
        float *g[N_PARAMS];
        network(n, N_PARAMS, size, params, grads, p, g);
        const float *s = states + n * B * D;
        const int64_t *act = actions + n * B, *lat = latents + n * B;

        /* forward: as ArnStack.__call__ */
        gemm(B, H1, D, s, D, 1, p[W1], H1, p[B1], a1, H1);
        leaky(a1, B * H1);
        gemm(B, H2, H1, a1, H1, 1, p[W2], H2, p[B2], hs, H2);
        leaky(hs, B * H2);
        for (long z = 0; z < Z; z++)
            for (long c = 0; c < H2; c++) hz[z * H2 + c] = p[ZW][z * H2 + c] + p[ZB][c];
        leaky(hz, Z * H2);
        gemm(Z, H3, H2, hz, H2, 1, p[WZ], H3, NULL, zt, H3); /* fc1's z block, per latent */
        gemm(B, H3, H2, hs, H2, 1, p[W3], H3, p[B3], u, H3);
        for (long i = 0; i < B; i++)
            for (long o = 0; o < H3; o++) u[i * H3 + o] += zt[lat[i] * H3 + o];
        leaky(u, B * H3);
        gemm(B, H4, H3, u, H3, 1, p[W4], H4, p[B4], v, H4);
        leaky(v, B * H4);
        gemm(B, A, H4, v, H4, 1, p[W5], A, p[B5], d, A); /* logits */

        /* cross-entropy of the batch mean; d (mean CE) / d logits = (softmax - one_hot(a)) / B */
        float loss = 0.0f;
        for (long i = 0; i < B; i++) {
            float *row = d + i * A, top = row[0], sum = 0.0f;
            for (long j = 1; j < A; j++) top = row[j] > top ? row[j] : top;
            for (long j = 0; j < A; j++) sum += expf(row[j] - top);
            /* log_softmax as torch takes it, (x - max) - log(sum): a confident row's loss, near
             * 0, keeps its digits (max + log(sum) - x_a would round at the scale of max) */
            const float log_sum = logf(sum);
            loss -= (row[act[i]] - top) - log_sum;
            for (long j = 0; j < A; j++) row[j] = expf((row[j] - top) - log_sum);
            row[act[i]] -= 1.0f;
            for (long j = 0; j < A; j++) row[j] /= (float)B;
        }
        losses[n] = loss / (float)B;

        /* backward, layer by layer from the logits: x^T @ d into each weight's gradient, then
         * d @ W^T through the LeakyReLU below */
        gemm(H4, A, B, v, 1, H4, d, A, NULL, g[W5], A);
        column_sums(d, B, A, g[B5]);
        back_through(B, ld, H4, A, d, p[W5], dT, dinT, dv);
        leaky_back(dv, v, B, H4, g[B4]);
        gemm(H3, H4, B, u, 1, H3, dv, H4, NULL, g[W4], H4);
        back_through(B, ld, H3, H4, dv, p[W4], dT, dinT, du);
        leaky_back(du, u, B, H3, g[B3]);
        weight_grad(B, H2, H3, hs, du, g[W3], dT);
        /* the z branch: each latent's rows of du, through fc1's z block and the embedding */
        memset(dtab, 0, (size_t)(Z * H3) * sizeof(float));
        for (long i = 0; i < B; i++)
            for (long o = 0; o < H3; o++) dtab[lat[i] * H3 + o] += du[i * H3 + o];
        gemm(H2, H3, Z, hz, 1, H2, dtab, H3, NULL, g[WZ], H3);
        back_through(Z, ldz, H2, H3, dtab, p[WZ], dT, dinT, g[ZW]);
        leaky_back(g[ZW], hz, Z, H2, g[ZB]);
        /* the state branch, down to the first layer */
        back_through(B, ld, H2, H3, du, p[W3], dT, dinT, dhs);
        leaky_back(dhs, hs, B, H2, g[B2]);
        weight_grad(B, H1, H2, a1, dhs, g[W2], dT);
        back_through(B, ld, H1, H2, dhs, p[W2], dT, dinT, da1);
        leaky_back(da1, a1, B, H1, g[B1]);
        gemm(D, H1, B, s, 1, D, da1, H1, NULL, g[W1], H1);
    }
    free(buf);
    return 0;
}
