"""Learning the latent policy: one run's pre-training and latent-learning loops (``single``),
a group's seeds trained as one batched ensemble (``ensemble``), the metrics sinks training
reports through (``sinks``), callbacks that may stop it (``callbacks``) and allocator hygiene
between phases (``memory``)."""
