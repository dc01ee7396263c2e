"""The networks, each defined once: the vector latent model and action remapper
(``vector``: the original ILPO's encoder, latent policy, latent-conditioned generator and ARN)
and their pixel forms (``pixel``: a convolutional encoder and decoder for image states)."""

LEAKY_SLOPE = 0.2
"""The LeakyReLU slope of every vector and pixel network (the original ILPO's); the compiled
loops (``ilpo.native``) are built with it. Here, torch-free, so the loader can read it."""
