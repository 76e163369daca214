"""A cached kernel never outlives a change of any kernel source."""

from nidm_ros import kernel_cache
from nidm_ros.kernel_cache import purge_stale


def test_cached_kernels_are_dropped_when_any_kernel_source_changes_and_kept_otherwise(tmp_path):
    (tmp_path / 'world.py').write_text('import numba\n')
    (tmp_path / 'plain.py').write_text('x = 1\n')
    caller_cache = tmp_path / 'caller' / '__pycache__'
    caller_cache.mkdir(parents=True)
    (tmp_path / 'caller' / 'rollout.py').write_text('import numba\n')

    def cache_files() -> set[str]:
        return {p.name for p in caller_cache.iterdir()}

    purge_stale(tmp_path)  # the first look records the sources
    (caller_cache / 'rollout.step-1.py311.nbi').write_text('index')
    (caller_cache / 'rollout.step-1.py311.1.nbc').write_text('code')
    assert purge_stale(tmp_path) == 0 and len(cache_files()) == 2  # nothing changed: kept
    (tmp_path / 'plain.py').write_text('x = 2\n')
    assert purge_stale(tmp_path) == 0  # not a kernel source
    (tmp_path / 'world.py').write_text('import numba\n# the callee changed\n')
    assert purge_stale(tmp_path) == 2 and not cache_files()  # the caller's cache held the old callee


def test_no_kernel_is_a_cached_numba_gufunc():
    # a cached gufunc is two cache files (kernel and wrapper); written by two processes at once (a demo's nodes
    # on a fresh checkout) they can disagree on the kernel's name, and every later load calls a null pointer
    # (numba issue 10128): the nodes ended with SIGSEGV. Arrays of drivers use compiled loops instead.
    from pathlib import Path
    import re

    package = Path(__file__).resolve().parents[1] / 'nidm_ros'
    cached_gufuncs = [str(path.relative_to(package)) for path in package.rglob('*.py')
                      if re.search(r'guvectorize\([^@]*cache\s*=\s*True', path.read_text(encoding='utf-8'))]
    assert not cached_gufuncs


def test_every_module_that_compiles_or_extends_numba_counts_as_a_kernel_source():
    sources = {path.relative_to(kernel_cache.PACKAGE).as_posix() for path in kernel_cache.kernel_sources()}
    assert {'sim/kernel.py', 'sim/views.py', 'prediction/kernel.py', 'learning/idm_filter/sampler.py'} <= sources
