"""Worker processes of the benchmark and the sweeps.

Each worker gets its share of the cores for numba's parallel kernels (one
thread each when there are as many workers as cores). The parallel DP
kernel starts one short parallel region per stage; with more threads than
cores its barrier waits for descheduled threads, which on this kind of
machine made a solve 30 times slower. Results do not depend on the thread
count (every grid state is computed on its own).

Workers are forked (fast to start) unless this process has already run a
parallel numba kernel: GNU OpenMP aborts a child forked after its threads
started, so such a process spawns its workers instead.
"""

from __future__ import annotations

import multiprocessing


def share_cores(jobs: int) -> None:
    """ProcessPoolExecutor initializer: numba threads for this worker's share of the cores."""
    import os

    import numba
    numba.set_num_threads(max(1, min(numba.config.NUMBA_NUM_THREADS,
                                     (os.cpu_count() or 1) // max(int(jobs), 1))))


def pool_context():
    """Multiprocessing context for worker pools: the default, or spawn after OpenMP started."""
    import numba
    try:
        numba.threading_layer()
    except ValueError:  # no parallel region has run in this process
        return multiprocessing.get_context()
    return multiprocessing.get_context("spawn")


def free_cores() -> int:
    """Cores of this process's affinity set that no other runnable task occupies now.

    Read from the kernel's instantaneous count of runnable tasks
    (``/proc/loadavg``, median of three samples 2 ms apart, this thread
    excluded), not from the 1-minute load average, which lags a job that
    has just started. At least 1; all of the affinity set where the count
    cannot be read.
    """
    import os
    import statistics
    import time

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    samples = []
    for _ in range(3):
        try:
            with open("/proc/loadavg") as fh:
                samples.append(int(fh.read().split()[3].split("/")[0]))
        except (OSError, ValueError, IndexError):
            return cores
        time.sleep(0.002)
    busy = max(0, int(statistics.median(samples)) - 1)
    return max(1, min(cores, cores - busy))


class numba_threads:
    """Context manager: numba's thread count for a parallel solve, restored on exit.

    Parameters
    ----------
    threads : int or None
        None (automatic): the cores free right now (:func:`free_cores`),
        capped by the current setting (a worker's share of the cores). The
        parallel DP kernels synchronise once per stage, so a thread that
        another job has descheduled stalls every stage: with one thread too
        many on a busy machine a solve took 30-260 times its quiet time.
        An int: that many threads (at most numba's ``NUMBA_NUM_THREADS``).
    """

    def __init__(self, threads=None):
        import numba

        from ems.errors import EmsInputError

        cap = numba.get_num_threads()
        if threads is None:
            self.threads = max(1, min(cap, free_cores()))
        else:
            if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
                raise EmsInputError(f"threads must be a positive integer or None (automatic), "
                                    f"got {threads!r}", parameter="threads")
            limit = numba.config.NUMBA_NUM_THREADS
            if threads > limit:
                raise EmsInputError(f"threads={threads} is above numba's limit of {limit} "
                                    "(NUMBA_NUM_THREADS)", parameter="threads")
            self.threads = threads
        self._saved = cap

    def __enter__(self):
        import numba
        numba.set_num_threads(self.threads)
        return self.threads

    def __exit__(self, *exc):
        import numba
        numba.set_num_threads(self._saved)
        return False
