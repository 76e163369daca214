"""
Keep numba's on-disk cache of the compiled kernels consistent with their sources.

Numba caches each compiled function beside its source file, keyed by that file's time stamp. A
kernel that calls one from another file (nidm_ros.prediction.kernel calls nidm_ros.sim.kernel)
has the callee compiled into it, so after an edit of the callee's file alone the caller's cache
still runs the old callee. `purge_stale` drops every cached kernel of the package whenever any
kernel source changed. The test suite and the benchmarks call it, as they run from the source
tree, and so does scripts/setup.sh for the installed copy before it compiles the kernels: a
reinstall writes the sources anew but leaves the cache files in __pycache__, and an unchanged
caller's file keeps its cache valid in numba's eyes (this ran the filter's sampler with an old
likelihood in session 13).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
STAMP = PACKAGE / '__pycache__' / 'kernel_sources.sha256'
"""The digest of the kernel sources the package's numba cache was built from."""


def kernel_sources(package: Path = PACKAGE) -> list[Path]:
    """Return the package's source files that compile kernels with numba, in a fixed order."""
    return sorted(path for path in package.rglob('*.py')
                  if any(marker in path.read_text(encoding='utf-8') for marker in ('import numba', 'from numba')))


def purge_stale(package: Path = PACKAGE) -> int:
    """
    Delete the package's cached kernels (*.nbi, *.nbc) if the kernel sources changed since they were built.

    :return: the number of cache files deleted (0 when the cache is current or cannot be written).
    """
    digest = hashlib.sha256()
    for path in kernel_sources(package):
        digest.update(path.relative_to(package).as_posix().encode() + b'\0' + path.read_bytes())
    stamp = package / '__pycache__' / STAMP.name
    try:
        if stamp.is_file() and stamp.read_text().strip() == digest.hexdigest():
            return 0
        deleted = 0
        for cached in (*package.rglob('__pycache__/*.nbi'), *package.rglob('__pycache__/*.nbc')):
            cached.unlink()
            deleted += 1
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest() + '\n')
        return deleted
    except OSError:  # a read-only install: its caches are as its files were written
        return 0


__all__ = ['kernel_sources', 'purge_stale']
