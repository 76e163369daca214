"""limit_threads reaches every BLAS the predictor uses, the one numba's compiled products call included."""

import subprocess
import sys


def test_every_blas_runs_on_one_thread_after_limit_threads_even_the_one_loaded_by_a_compiled_product():
    # a fresh process: the BLAS libraries a test process loaded before would hide what an entry point sees
    code = """
import numba, numpy as np
from threadpoolctl import threadpool_info
from nidm_ros.threads import limit_threads
limit_threads(1)

@numba.njit
def product(a, b):
    return np.dot(a, b)

product(np.ones((64, 64), np.float32), np.ones((64, 64), np.float32))
blas = [(info["filepath"], info["num_threads"]) for info in threadpool_info() if info["user_api"] == "blas"]
assert len(blas) >= 1 and all(n == 1 for _, n in blas), blas
print(len(blas))
"""
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
