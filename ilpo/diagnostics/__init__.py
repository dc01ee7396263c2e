"""Diagnostics of expert data and training runs: mode collapse (``collapse``), Procrustes
disparities (``procrustes``) and cluster-count selection (``selection``)."""
