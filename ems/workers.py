"""Worker processes of the benchmark and the sweeps, and the DP kernels' thread counts.

Each worker gets its share of the cores for numba's parallel kernels (one
thread each when there are as many workers as cores). A parallel DP stage
ends in a barrier; with more threads than free cores that barrier waits for
a descheduled thread at every stage, which on this kind of machine made a
solve 30-260 times slower. A solve therefore starts on the cores free at
its start (:class:`numba_threads`) and re-chooses the count between blocks
of stages by timing them (:class:`ThreadChooser`), so a job that starts or
ends during the solve is followed. Results do not depend on the thread
count (every grid state is computed on its own).

Workers are forked (fast to start) unless this process has already run a
parallel numba kernel: GNU OpenMP aborts a child forked after its threads
started, so such a process spawns its workers instead.
"""

from __future__ import annotations

import math
import multiprocessing
import threading

#: Per-thread state of :class:`numba_threads`: whether the count was chosen
#: automatically (so a solve may change it between blocks of stages) and its cap.
_STATE = threading.local()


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

        self._automatic = threads is None
        self._outer = None

    def __enter__(self):
        import numba
        numba.set_num_threads(self.threads)
        self._outer = getattr(_STATE, "adaptive", None)
        # The chooser's state carries from one backward pass to the next within
        # this solve (the pilot's experience of the machine spares the main pass probes).
        _STATE.adaptive = (self.threads, self._saved, {}) if self._automatic else None
        return self.threads

    def __exit__(self, *exc):
        import numba
        numba.set_num_threads(self._saved)
        _STATE.adaptive = self._outer
        return False


def thread_chooser():
    """A :class:`ThreadChooser` for the solve running now, or None (count fixed by the caller).

    Inside ``numba_threads(None)`` (the solvers' default) the count may move
    between 1 and the cap; inside ``numba_threads(N)`` it stays N.
    """
    state = getattr(_STATE, "adaptive", None)
    if state is None or state[1] <= 1:
        return None
    return ThreadChooser(state[0], state[1], memory=state[2])


class ThreadChooser:
    """Thread count per block of DP stages, picked by measuring the blocks themselves.

    A parallel DP stage ends in a barrier, so one descheduled thread stalls
    the whole stage: on a busy machine two threads can be ten times slower
    than one, on a quiet one about 1.5 times faster, and which holds can
    change during a solve (another job starts or ends). The stage loop
    therefore runs in blocks (:data:`BLOCK_STAGES`); the chooser keeps the
    time per unit of work (the caller's estimate of each stage's work) of
    the last few blocks (median) with one thread and with all of them, runs
    the blocks on the faster, and now and then runs a short probe block
    (:data:`PROBE_SECONDS` long, at least :data:`PROBE_STAGES`) on the other to
    see whether it has become clearly faster (:data:`SWITCH_FRACTION`). A probe
    that loses doubles the interval to the next one, so on a machine whose state
    does not change probing costs a few per cent at most. Results do not depend on the thread count.

    Parameters
    ----------
    start : int
        Thread count of the first block (the cores free when the solve started).
    cap : int
        The largest count to use (numba's setting outside the solve).
    memory : dict, optional
        Shared by the choosers of one solve: each starts from the count,
        probe interval and estimates the previous one ended with.
    """

    #: Stages per block.
    BLOCK_STAGES = 32
    #: Fewest stages of a probe block on the other thread count (one: on a busy machine a
    #: stage on all threads can take 50 times its time on one, and one stage shows it).
    PROBE_STAGES = 1
    #: A probe runs at least this long at the current count's pace [s]: the first parallel
    #: region after a change of count wakes the other threads (about 0.1 ms here), which
    #: a one-stage probe of a short stage (P2 NEDC: 0.15 ms) counted as its own time, so
    #: that a solve started on one thread never came back to two.
    PROBE_SECONDS = 2e-3
    #: Blocks between probes at first; doubled after each probe that loses.
    FIRST_INTERVAL = 2
    #: A probe wins when its time per unit of work is below this fraction of the current's.
    SWITCH_FRACTION = 0.85
    #: Blocks per thread count whose median is its estimate.
    MEMORY = 3

    def __init__(self, start: int, cap: int, memory: dict | None = None):
        self.cap = max(1, int(cap))
        self.current = 1 if int(start) < self.cap else self.cap
        self.per_stage_s = {}
        self.interval = self.FIRST_INTERVAL
        self.until_probe = self.FIRST_INTERVAL
        self.history = []
        self.memory = memory
        self.stage_s = 0.0           # seconds per stage of the last block at the current count
        if memory:
            self.current = memory["current"]
            self.interval = self.until_probe = memory["interval"]
            self.per_stage_s = {k: list(v) for k, v in memory["per_stage_s"].items()}
            self.stage_s = memory.get("stage_s", 0.0)

    def next_block(self, stages_left: int):
        """(threads, stages) of the next block."""
        if self.cap <= 1:
            return 1, stages_left
        other = self.cap if self.current == 1 else 1
        if self.until_probe <= 0:
            probe = self.PROBE_STAGES
            if self.stage_s > 0.0:
                probe = max(probe, min(self.BLOCK_STAGES,
                                       math.ceil(self.PROBE_SECONDS / self.stage_s)))
            return other, min(probe, stages_left)
        return self.current, min(self.BLOCK_STAGES, stages_left)

    def record(self, threads: int, stages: int, seconds: float, work: float | None = None):
        """Time of a block just run; may switch the count of the next blocks.

        ``work``: the block's work in any unit (default: its stage count),
        so that blocks of cheap and of costly stages compare fairly.
        """
        if stages <= 0:
            return
        import statistics

        work = float(stages if work is None else work)
        self.history.append((threads, stages, seconds))
        recent = self.per_stage_s.setdefault(threads, [])
        recent.append(seconds / max(work, 1e-300))
        del recent[:-self.MEMORY]
        if threads == self.current:
            self.stage_s = seconds / stages
            self.until_probe -= 1
            return
        # A probe. On a busy machine the time of a block on all threads is
        # heavy-tailed (a lucky probe finds both threads running), so the
        # estimates are medians of the last few blocks: a switch needs the
        # probe and its recent predecessors to beat the current count's recent
        # blocks clearly; a probe that wins alone is repeated soon.
        mine = statistics.median(self.per_stage_s.get(self.current, [float("inf")]))
        theirs = statistics.median(recent)
        if theirs < self.SWITCH_FRACTION * mine:
            self.current = threads
            self.interval = self.FIRST_INTERVAL
        elif recent[-1] < self.SWITCH_FRACTION * mine:
            self.interval = self.FIRST_INTERVAL
        else:
            self.interval *= 2
        self.until_probe = self.interval

    def run(self, n_stages: int, block, work=None) -> None:
        """Run stages ``n_stages - 1`` down to 0 as ``block(k_stop, k_start)`` calls.

        ``work[k]``: an estimate of stage k's work (states evaluated, plant
        steps run), by which block times are compared; default one per stage.
        Sets numba's thread count before each block; the caller restores it
        (the solvers run inside :class:`numba_threads`).
        """
        import time

        import numba

        cumulative = None
        if work is not None:
            import numpy as np
            cumulative = np.concatenate(([0.0], np.cumsum(np.asarray(work, dtype=float))))
        k = int(n_stages)
        while k > 0:
            threads, stages = self.next_block(k)
            numba.set_num_threads(threads)
            t0 = time.perf_counter()
            block(k - stages, k)
            seconds = time.perf_counter() - t0
            amount = None if cumulative is None else cumulative[k] - cumulative[k - stages]
            self.record(threads, stages, seconds, amount)
            k -= stages
        if self.memory is not None:
            self.memory.update(current=self.current, interval=self.interval,
                               stage_s=self.stage_s,
                               per_stage_s={k: list(v) for k, v in self.per_stage_s.items()})
