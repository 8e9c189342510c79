"""Array views that are not reference-counted, for the hot loops of compiled kernels.

numba counts the owners of every array: each array variable of a compiled
function, and each array argument of an inlined helper, updates the count
atomically when it is bound and when it dies. In a step loop that calls
small helpers over tables (the plant step, a DP stage) these updates cost
more than the arithmetic. :func:`borrowed` returns a view of the same data
without an owner (like ``numba.carray``'s), whose count updates compile to
nothing. It is only for use inside one call whose arguments keep the data
alive: never return it, store it or let it outlive them.

A kernel's own scratch array can be borrowed too, if its owner is kept to
the end: numba releases a local array after its last use, so the owner is
named once more after the loop that uses the view (:func:`keep_alive`).
"""

from __future__ import annotations

from numba import config, types
from numba.extending import intrinsic


@intrinsic
def borrowed(typingctx, arr):
    """A view of ``arr`` (same data, shape and strides) that is not reference-counted."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        out = context.make_array(arr)(context, builder)
        context.populate_array(out, data=src.data, shape=src.shape, strides=src.strides,
                               itemsize=src.itemsize, meminfo=None)
        return out._getvalue()

    return arr(arr), codegen


@intrinsic
def keep_alive(typingctx, arr):
    """Nothing, at run time: a use of ``arr`` (an array or a tuple of them), so its owner
    lives to this point.

    Put after the last use of a :func:`borrowed` view of a local array.
    """
    if not (isinstance(arr, types.Array) or (isinstance(arr, types.BaseTuple) and all(
            isinstance(t, types.Array) for t in arr.types))):
        return None

    def codegen(context, builder, signature, args):
        return context.get_dummy_value()

    return types.none(arr), codegen


if config.DISABLE_JIT:  # the interpreted kernels (NUMBA_DISABLE_JIT=1): the array itself
    def borrowed(arr):  # noqa: F811
        """``arr`` itself (numba's JIT is disabled: nothing is reference-counted here)."""
        return arr

    def keep_alive(arr):  # noqa: F811
        """Nothing (numba's JIT is disabled)."""


__all__ = ["borrowed", "keep_alive"]
