"""From latent actions to real ones: one run's action-remapping network and its training in the
environment (``single``), many runs' remapping batched over vector environments
(``batched``), and the greedy agents and episode returns both evaluate with (``evaluate``)."""
