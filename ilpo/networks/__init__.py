"""The networks, each defined once: the vector latent model and action remapper
(``vector``: the original ILPO's encoder, latent policy, latent-conditioned generator and ARN)
and their pixel forms (``pixel``: a convolutional encoder and decoder for image states)."""
