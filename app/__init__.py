"""ILPO Studio service: FastAPI runs API, worker processes, live metrics in SQLite.

Importing ``app`` is cheap on purpose: the server must not import torch (workers do), so
heavy imports live inside the functions that need them.
"""

__version__ = "0.1.0"
