"""
How many threads the numeric libraries of a process use: set once, by the process's entry point.

The predictor's compiled rollout multiplies small matrices through numba's BLAS (scipy's
OpenBLAS); torch runs the models' layers on its own pool. On a few shared cores, more than one
thread per pool makes those threads wait on each other: a 6-vehicle prediction took 112 ms
instead of 20 ms next to other jobs with OpenBLAS's default of one thread per core. Entry points
that predict or evaluate (the predictor node, `nidm evaluate`'s workers, the benchmarks) call
`limit_threads` at their start; a library user does the same in a process that predicts on
shared cores.
"""

from __future__ import annotations

from typing import Any

_LIMITS: list[Any] = []
"""The threadpoolctl limits in force (kept so that nothing restores them behind our back)."""


def limit_threads(threads: int = 1) -> bool:
    """
    Run every BLAS library of this process, and torch's pool in the calling thread, on `threads` threads.

    torch's pool is its intra-op pool; its count is OpenMP's, which is per thread: a thread that runs
    torch models sets its own with torch.set_num_threads, as the predictor node's worker does.

    The BLAS limit needs threadpoolctl (pinned in requirements.txt; rosdistro has no key for it, so
    a colcon build from apt packages may lack it: then set OPENBLAS_NUM_THREADS=1 instead).

    :param threads: the number of threads, at least 1.
    :return: whether the BLAS libraries were limited too.
    """
    import torch

    threads = max(1, int(threads))
    torch.set_num_threads(threads)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return False
    # threadpoolctl limits the libraries loaded so far. numba's np.dot calls scipy's own OpenBLAS (through
    # scipy.linalg.cython_blas), which is loaded only when a kernel first needs it: load it now, or the
    # compiled rollout's products run on one spinning thread per core (seen in session 23 with perf)
    import scipy.linalg.cython_blas  # noqa: F401
    _LIMITS.append(threadpool_limits(limits=threads, user_api='blas'))
    return True


__all__ = ['limit_threads']
