"""The record walk of a decompressed MCAP chunk, compiled (numba): logs/columns.py's ``walk`` for long files.

A chunk's records are ``opcode (u8) | length (u64) | body`` back to back; the walk returns where
each starts and its opcode, and stops at the first record that runs past the chunk's end or a
message record shorter than its fixed header (``WALK_ERRORS`` in logs/columns.py says which).
Its twin in Python is ``columns.walk_py`` (the same arrays; tests/logs/test_columns.py checks
both on random bytes).  Loading it from numba's cache costs ~0.4 s, so ``columns.walk`` only
calls it once a file has had ``KERNEL_AFTER`` records; imported only then (numba with it).
"""
from __future__ import annotations

import numba
import numpy as np
from numba import njit

JIT = not numba.config.DISABLE_JIT
"""numba compiles (with NUMBA_DISABLE_JIT=1 the kernel would be a slow Python loop: the twin runs instead)."""


@njit(cache=True)
def walk_kernel(b: np.ndarray) -> tuple:
    """A decompressed chunk's records in order: (offsets, opcodes, error); error indexes WALK_ERRORS
    (the records before the bad one are returned)."""
    n = b.size
    offs = np.empty(n // 9 + 1, dtype=np.int64)
    ops = np.empty(n // 9 + 1, dtype=np.uint8)
    k = 0
    p = 0
    err = 0
    while p + 9 <= n:
        length = np.uint64(0)
        for i in range(8, 0, -1):
            length = (length << np.uint64(8)) | np.uint64(b[p + i])
        if length > np.uint64(n - p - 9):
            err = 1
            break
        op = b[p]
        if op == 5 and length < np.uint64(22):
            err = 2
            break
        offs[k] = p
        ops[k] = op
        k += 1
        p += 9 + np.int64(length)
    if err == 0 and p != n:
        err = 3
    return offs[:k], ops[:k], err
