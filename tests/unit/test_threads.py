"""Thread count of the parallel DP kernels: chosen from the free cores, restored after a solve."""

import subprocess
import sys
import time

import numba
import pytest

from ems.dp import solve
from ems.errors import EmsInputError
from ems.workers import free_cores, numba_threads

BUSY = "import time\nt = time.time()\nwhile time.time() - t < 20: pass\n"


def test_free_cores_drop_while_other_jobs_run():
    """Two CPU-bound processes leave at most cores - 2 free (at least 1)."""
    import os
    cores = len(os.sched_getaffinity(0))
    jobs = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(2)]
    try:
        time.sleep(0.5)
        assert free_cores() <= max(1, cores - 2)
    finally:
        for job in jobs:
            job.kill()
            job.wait()


def test_thread_count_is_restored_and_the_result_does_not_depend_on_it():
    before = numba.get_num_threads()
    one = solve("series_phev", "ECE15", nx=201, nu=21, threads=1)
    assert numba.get_num_threads() == before
    many = solve("series_phev", "ECE15", nx=201, nu=21, threads=numba.config.NUMBA_NUM_THREADS)
    assert one.bound_kg == many.bound_kg
    with numba_threads(1) as n:
        assert n == 1 and numba.get_num_threads() == 1
    assert numba.get_num_threads() == before


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, 10_000])
def test_bad_thread_counts_are_refused(bad):
    with pytest.raises(EmsInputError, match="threads"):
        solve("series_phev", "ECE15", nx=51, nu=11, threads=bad)
