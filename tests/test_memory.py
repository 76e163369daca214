"""A predicting process keeps the blocks it frees for reuse (nidm_ros.memory)."""

import ctypes
import subprocess
import sys
import textwrap

import pytest

MAPPED = textwrap.dedent("""
    import ctypes, sys
    from nidm_ros.memory import keep_freed_memory

    class MallInfo2(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in (
            'arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks', 'uordblks', 'fordblks', 'keepcost')]

    libc = ctypes.CDLL(None)
    libc.mallinfo2.restype = MallInfo2
    libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    applied = keep_freed_memory() if sys.argv[1] == 'kept' else False
    before = libc.mallinfo2().hblkhd
    block = libc.malloc(4 << 20)  # 4 MiB: a 50-vehicle prediction's temporary
    mapped = libc.mallinfo2().hblkhd - before
    libc.free(block)
    print(applied, mapped)
""")


def mapped_bytes(mode):
    done = subprocess.run([sys.executable, '-c', MAPPED, mode], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    applied, mapped = done.stdout.split()
    return applied == 'True', int(mapped)


@pytest.mark.skipif(not sys.platform.startswith('linux') or not hasattr(ctypes.CDLL(None), 'mallinfo2'),
                    reason='glibc 2.33 or later reports its mapped blocks')
def test_a_block_of_megabytes_comes_from_the_heap_once_freed_memory_is_kept():
    applied, mapped = mapped_bytes('default')
    assert not applied and mapped >= 4 << 20  # glibc's default: mapped afresh, and unmapped when freed
    applied, mapped = mapped_bytes('kept')
    assert applied and mapped == 0  # from the heap, where a freed block is reused
