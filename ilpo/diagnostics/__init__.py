"""Diagnostics of expert data and training runs (Procrustes analysis, cluster-count selection)."""
