"""Arrays handed to compiled code by address: one int64 table instead of many array
arguments. numba unboxes every array argument on every call (about 0.1 µs an array, with
the tuples around them), so a kernel called every tick with dozens of arrays spends
microseconds before it starts; a table of their addresses costs one array.

``array_table(arrays)`` holds, for each C-contiguous array of one to three dimensions
(float64, int64, bool, or a record array), its data address and its shape; ``f64_1d`` /
``f64_2d`` / ``f64_3d`` / ``i64_1d`` / ``bool_1d`` (table, k) give array ``k`` back inside
a kernel, over the same memory, and ``carray(pointer(address(table, k)), 1)`` a (1,) record
array with ``pointer = pointer_intrinsic(numba.from_dtype(its dtype))``. The arrays must
outlive every use of the table: their owner keeps them, and whoever builds a table keeps
the arrays beside it. ``pointer_intrinsic`` is the typed pointer of an address that these
views (and ``plant.mjc``'s) are made of.
"""

from __future__ import annotations

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

__all__ = ["address", "array_table", "bool_1d", "f64_1d", "f64_2d", "f64_3d", "i64_1d", "pointer_intrinsic"]

_ENTRY = 4
"""int64 values per array in an :func:`array_table`: the address and three dimensions."""


def pointer_intrinsic(dtype):
    """A numba intrinsic turning an int64 address into a typed ``CPointer(dtype)``."""

    def impl(typingctx, address):
        if not isinstance(address, types.Integer):
            return None
        sig = types.CPointer(dtype)(address)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    return intrinsic(impl)


_f64_pointer = pointer_intrinsic(types.float64)
_i64_pointer = pointer_intrinsic(types.int64)
_bool_pointer = pointer_intrinsic(types.boolean)


def array_table(arrays) -> np.ndarray:
    """int64 (4 n,): for each of the ``n`` arrays, in order, its data address and its
    shape padded with ones to three dimensions; ``ValueError`` naming an array that is not
    a C-contiguous float64, int64, bool or record array of one to three dimensions."""
    table = np.ones(_ENTRY * len(arrays), dtype=np.int64)
    for k, a in enumerate(arrays):
        if (
            type(a) is not np.ndarray
            or not (a.dtype in (np.float64, np.int64, np.bool_) or a.dtype.names)
            or not a.flags.c_contiguous
            or not 1 <= a.ndim <= 3
        ):
            raise ValueError(
                f"arrays[{k}] = {a!r}: expected a C-contiguous float64, int64, bool or record "
                "array of 1 to 3 dimensions (its memory is read by address)"
            )
        table[_ENTRY * k] = a.ctypes.data
        table[_ENTRY * k + 1 : _ENTRY * k + 1 + a.ndim] = a.shape
    return table


@njit(cache=True)
def f64_1d(table, k):
    """Array ``k`` of :func:`array_table` ``table``, a 1-D float64 array."""
    i = 4 * k
    return carray(_f64_pointer(table[i]), table[i + 1])


@njit(cache=True)
def f64_2d(table, k):
    """Array ``k`` of :func:`array_table` ``table``, a 2-D float64 array."""
    i = 4 * k
    return carray(_f64_pointer(table[i]), (table[i + 1], table[i + 2]))


@njit(cache=True)
def f64_3d(table, k):
    """Array ``k`` of :func:`array_table` ``table``, a 3-D float64 array."""
    i = 4 * k
    return carray(_f64_pointer(table[i]), (table[i + 1], table[i + 2], table[i + 3]))


@njit(cache=True)
def i64_1d(table, k):
    """Array ``k`` of :func:`array_table` ``table``, a 1-D int64 array."""
    i = 4 * k
    return carray(_i64_pointer(table[i]), table[i + 1])


@njit(cache=True)
def bool_1d(table, k):
    """Array ``k`` of :func:`array_table` ``table``, a 1-D bool array."""
    i = 4 * k
    return carray(_bool_pointer(table[i]), table[i + 1])


@njit(cache=True)
def address(table, k):
    """The data address of array ``k`` of :func:`array_table` ``table``."""
    return table[4 * k]
