"""ems.views: a borrowed view of a kernel's own scratch stays valid while keep_alive holds
its owner (numba releases a local array after its last use)."""

from __future__ import annotations

import numpy as np
from numba import njit

from ems.views import borrowed, keep_alive

N = 200


@njit
def _damage(view, n):
    """Write into ``view`` and allocate an array of its size ``n`` times: the count of steps
    where the view lost what was just written (the allocator handed its memory out again)."""
    bad = 0
    for i in range(n):
        view[:] = i
        tmp = np.full(view.shape, -1.0)
        bad += (view.ravel()[0] != i) + (tmp.ravel()[0] != -1.0)
    return bad


@njit
def _scratch_kept(n):
    own = np.zeros(64)
    bad = _damage(borrowed(own), n)
    keep_alive(own)
    return bad


@njit
def _tuple_kept(n):
    a, b = np.zeros(64), np.zeros((2, 32))
    owners = (a, b)
    bad = _damage(borrowed(a), n) + _damage(borrowed(b), n)
    keep_alive(owners)
    return bad


@njit
def _scratch_not_kept(n):
    own = np.zeros(64)
    return _damage(borrowed(own), n)  # own's last use is the borrow: released before the loop


def test_the_probe_sees_a_released_scratch():
    """Without keep_alive the owner dies at its last use, before the loop, and the next
    array of its size takes its memory: the probe counts the damage (so it can fail)."""
    assert _scratch_not_kept(N) > N // 2


def test_keep_alive_holds_an_array_and_a_tuple_of_arrays():
    assert _scratch_kept(N) == 0
    assert _tuple_kept(N) == 0
