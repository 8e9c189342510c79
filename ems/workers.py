"""Worker processes of the benchmark and the sweeps.

Each worker runs its compiled kernels on one thread: the processes already
use the cores, and numba's parallel DP kernel starts one short parallel
region per stage, which under oversubscription (two processes x two
threads on two cores) waits for descheduled threads and ran 30 times
slower on this kind of machine.
"""

from __future__ import annotations


def one_numba_thread() -> None:
    """ProcessPoolExecutor initializer: numba's parallel kernels use one thread here."""
    import numba
    numba.set_num_threads(1)
