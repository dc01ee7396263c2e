"""The environments runs act in: the catalog and its registration (``registry``: the paper's
Gymnasium environments, their stochastic variants and ours), our two-player Pong (``pong``) and
the vectorised numpy copies that batched remapping steps (``vector``)."""
