"""Suite-wide set-up: the tests run the source tree's kernels, never a stale numba cache of them."""

from nidm_ros.kernel_cache import purge_stale


def pytest_sessionstart(session) -> None:
    """Drop numba's cached kernels if any kernel source changed since they were compiled (kernel_cache)."""
    purge_stale()
