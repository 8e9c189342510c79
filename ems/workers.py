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
