"""Thread count of the parallel DP kernels: chosen from the free cores, restored after a solve."""

import subprocess
import sys
import time

import numba
import numpy as np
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


def _fake_run(chooser, n_stages, seconds_per_stage):
    """Run the chooser over ``n_stages`` with a fake clock; the blocks it asked for."""
    blocks = []
    k = n_stages
    while k > 0:
        threads, stages = chooser.next_block(k)
        blocks.append((threads, k - stages, k))
        chooser.record(threads, stages, stages * seconds_per_stage[threads])
        k -= stages
    return blocks


def test_chooser_covers_every_stage_once_from_the_end():
    from ems.workers import ThreadChooser
    blocks = _fake_run(ThreadChooser(2, 2), 1180, {1: 1e-3, 2: 6e-4})
    covered = [k for _, lo, hi in blocks for k in range(hi - 1, lo - 1, -1)]
    assert covered == list(range(1179, -1, -1))


def test_chooser_moves_to_the_faster_count_and_probes_less_when_it_stays():
    """Starting on 2 threads while 1 is five times faster (a busy machine): it switches at
    the first probe, and probes of the slower count become rarer (interval doubling)."""
    from ems.workers import ThreadChooser
    chooser = ThreadChooser(2, 2)
    blocks = _fake_run(chooser, 3000, {1: 1e-3, 2: 5e-3})
    assert chooser.current == 1
    probes = [i for i, (threads, lo, hi) in enumerate(blocks) if threads == 2 and i > 0]
    gaps = np.diff(probes)
    assert len(probes) >= 3 and np.all(gaps[1:] >= gaps[:-1]) and gaps[-1] > gaps[0]
    stages_on_two = sum(hi - lo for threads, lo, hi in blocks if threads == 2)
    assert stages_on_two < 0.1 * 3000


def test_chooser_goes_back_to_all_threads_when_they_become_faster():
    from ems.workers import ThreadChooser
    chooser = ThreadChooser(1, 2)                 # started on a busy machine
    _fake_run(chooser, 200, {1: 1e-3, 2: 5e-3})
    assert chooser.current == 1
    _fake_run(chooser, 2000, {1: 1e-3, 2: 6e-4})  # the other job ended
    assert chooser.current == 2


def test_short_stages_come_back_to_all_threads_despite_the_wake_up():
    """Stages of 0.15 ms, 1.7 x faster on two threads, but the first block after a change
    of count pays 0.3 ms to wake the threads (what a P2 NEDC solve sees): a solve started on
    one thread moves to two, because its probes run long enough to show the gain."""
    from ems.workers import ThreadChooser
    chooser = ThreadChooser(1, 2)
    per_stage = {1: 1.5e-4, 2: 0.9e-4}
    k, last = 1180, 1
    while k > 0:
        threads, stages = chooser.next_block(k)
        wake = 3e-4 if threads != last else 0.0
        chooser.record(threads, stages, stages * per_stage[threads] + wake)
        last = threads
        k -= stages
    assert chooser.current == 2


def test_automatic_threads_adapt_only_when_not_fixed():
    from ems.workers import thread_chooser
    assert thread_chooser() is None               # outside a solve
    with numba_threads(1):
        assert thread_chooser() is None
    with numba_threads(None):
        chooser = thread_chooser()
        cap = numba.get_num_threads() if chooser is None else chooser.cap
        assert chooser is None or cap >= 2


def test_thread_count_changed_between_blocks_changes_no_bit(monkeypatch):
    """Blocks of 3 stages, a probe on the other count every other block: the same policy,
    cost-to-go and trajectory as one thread throughout."""
    from ems.workers import ThreadChooser
    monkeypatch.setattr(ThreadChooser, "BLOCK_STAGES", 3)
    monkeypatch.setattr(ThreadChooser, "PROBE_STAGES", 2)
    monkeypatch.setattr(ThreadChooser, "FIRST_INTERVAL", 1)
    monkeypatch.setattr("ems.workers.free_cores", lambda: 2)
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs two numba threads")
    before = numba.get_num_threads()
    numba.set_num_threads(2)
    seen = []
    record = ThreadChooser.record
    monkeypatch.setattr(ThreadChooser, "record",
                        lambda self, t, s, sec, work=None: (seen.append(t),
                                                                 record(self, t, s, sec, work)))
    try:
        mixed = solve("series_phev", "ECE15", nx=201, nu=21)
        one = solve("series_phev", "ECE15", nx=201, nu=21, threads=1)
    finally:
        numba.set_num_threads(before)
    assert set(seen) == {1, 2}
    assert np.array_equal(mixed.policy, one.policy)
    assert np.array_equal(mixed.cost_to_go, one.cost_to_go)
    assert np.array_equal(mixed.result.state, one.result.state)
