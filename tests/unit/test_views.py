"""ems.views: a borrowed view of a kernel's own scratch stays valid while keep_alive holds
its owner (numba releases a local array after its last use)."""

from __future__ import annotations

import numpy as np
from numba import njit

from ems.views import borrowed, keep_alive

N = 200


@njit
def _probe(view, i, tmp):
    """1 if the view lost what was just written or the new array overlaps it."""
    return (view.ravel()[0] != i) + (tmp.ravel()[0] != -1.0)


@njit
def _scratch_kept(n):
    own = np.zeros(64)
    view = borrowed(own)
    bad = 0
    for i in range(n):
        view[:] = i
        # An array of the same size: the allocator would hand back a released scratch.
        bad += _probe(view, i, np.full(64, -1.0))
    keep_alive(own)
    return bad


@njit
def _tuple_kept(n):
    a, b = np.zeros(64), np.zeros((2, 32))
    owners = (a, b)
    va, vb = borrowed(a), borrowed(b)
    bad = 0
    for i in range(n):
        va[:] = i
        vb[:] = i
        bad += _probe(va, i, np.full(64, -1.0)) + _probe(vb, i, np.full((2, 32), -1.0))
    keep_alive(owners)
    return bad


@njit
def _scratch_not_kept(n):
    own = np.zeros(64)
    view = borrowed(own)
    bad = 0
    for i in range(n):
        view[:] = i
        bad += _probe(view, i, np.full(64, -1.0))
    return bad


def test_the_probe_sees_a_released_scratch():
    """Without keep_alive the owner dies at its last use, before the loop, and the next
    array of its size takes its memory: the probe counts the damage (so it can fail)."""
    assert _scratch_not_kept(N) > N // 2


def test_keep_alive_holds_an_array_and_a_tuple_of_arrays():
    assert _scratch_kept(N) == 0
    assert _tuple_kept(N) == 0
