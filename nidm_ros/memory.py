"""
How a predicting process keeps the memory it frees: set once, by the process's entry point.

A prediction of many vehicles makes temporaries of a few MB (NIDM draws 8·K latents per driver from its
prior and decodes every one to θ_IDM before the history reweights them). glibc's malloc maps each block
above its mmap threshold afresh from the kernel and unmaps it when it is freed, so every prediction
pays the page faults of touching new memory again. `keep_freed_memory` raises the thresholds: freed
blocks stay in the heap and the next prediction reuses them. The predictor node (like every node,
nidm_ros.nodes.runtime.run_node) and bench/bench_inference.py call it at their start; a library user
may do the same in a process that predicts.
"""

from __future__ import annotations

import ctypes
import sys

MMAP_THRESHOLD = 32 * 1024 * 1024
"""Blocks below this many bytes come from the heap (glibc's ceiling for M_MMAP_THRESHOLD on 64-bit)."""
TRIM_THRESHOLD = 2 * MMAP_THRESHOLD
"""Free memory at the heap's top is given back to the system only above this many bytes."""
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h


def keep_freed_memory() -> bool:
    """
    Keep the blocks this process frees (up to MMAP_THRESHOLD each) in its heap for reuse.

    :return: whether the C library took the setting (glibc on Linux; elsewhere nothing changes).
    """
    if not sys.platform.startswith('linux'):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # no C library symbols, or one without mallopt
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
