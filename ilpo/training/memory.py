"""Keeping freed memory in the process: the batched engines' tensors are megabytes each.

glibc's malloc serves a large block (above a threshold that starts at 128 KiB) with a fresh
``mmap`` and gives it back to the system on ``free``, and trims the top of its heap when much of
it is free. A stacked ensemble or ARN stack allocates and frees the same multi-megabyte
activations and gradients on every step, so every step page-faults them in again (a fresh page
costs the kernel a fault and a zero fill): measured on the 12-member latent ensemble, ~1,600
faults per step and ~25% of its CPU time. ``retain_freed_memory`` tells malloc to keep what
is freed for the next allocation instead. The process's resident memory stays at its peak,
which a training process reaches within its first steps anyway.
"""

from __future__ import annotations

import ctypes
import platform

_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3  # glibc's mallopt parameters
_MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's largest; bigger blocks are still mmap-ed
_TRIM_THRESHOLD = 2**31 - 1  # (a C int) trim the heap's top only past 2 GiB free
_TOP_PAD = 16 * 1024 * 1024  # grow the heap 16 MiB at a time

_done = False


def retain_freed_memory() -> bool:
    """Sets glibc malloc to keep freed blocks (idempotent); False where libc is not glibc."""
    global _done
    if _done:
        return True
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    ok = all(
        libc.mallopt(param, value) == 1
        for param, value in (
            (_M_MMAP_THRESHOLD, _MMAP_THRESHOLD),
            (_M_TRIM_THRESHOLD, _TRIM_THRESHOLD),
            (_M_TOP_PAD, _TOP_PAD),
        )
    )
    _done = ok
    return ok
