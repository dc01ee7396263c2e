"""Whole runs: one run's pipeline from dataset to evaluated policy (``pipeline``) and a group of
seeds run together (``group``), each member still a normal run with its files and metrics."""
