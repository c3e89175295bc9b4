"""MuJoCo's C API from compiled code: ``mj_step`` called inside numba kernels, so that the
4.5 kHz leg loop runs several physics steps without returning to Python.

``MJ_STEP`` is the address of ``mj_step`` in the ``libmujoco`` that the ``mujoco`` Python
bindings load (0 where it cannot be found: the simulator then steps from Python), and
``c_call2(fn, a, b)`` calls a C function ``void fn(void*, void*)`` at that address from a
numba kernel, here ``mj_step(model, data)`` with ``MjModel._address`` and
``MjData._address``. The address is an argument, not a constant of the compiled code, so
the kernels stay in numba's on-disk cache.

``address_table(arrays)`` and ``f64_at`` / ``i32_at`` hand a kernel many arrays as one
int64 array of (address, size) pairs: numba unboxes each array argument on every call
(about 0.15 µs an array, with the tuples around them), so a kernel called every tick with
thirty arrays spends some 5 µs before it starts; one table costs one array. The arrays
must be contiguous and outlive the table's use: their owner keeps them (``MjData``'s
arrays live as long as the ``MjData``).
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os

import mujoco
import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.extending import intrinsic

from cheetah3_gym.plant.addresses import pointer_intrinsic


def _mj_step_address() -> int:
    here = os.path.dirname(mujoco.__file__)
    names = sorted(
        glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib"))
    )
    if not names or not hasattr(mujoco.MjData, "_address"):
        return 0
    try:
        lib = ctypes.CDLL(names[0])  # the library the bindings already loaded (same handle)
        return int(ctypes.cast(lib.mj_step, ctypes.c_void_p).value or 0)
    except (OSError, AttributeError):
        return 0


MJ_STEP: int = _mj_step_address()
"""Address of ``mj_step`` (0: unavailable, and the simulator steps from Python; so does
``Simulator(compiled_loop=False)``)."""


@intrinsic
def c_call2(typingctx, fn, a, b):
    """``fn(a, b)`` for a C function ``void fn(void*, void*)``; all three are addresses (int64)."""
    if not all(isinstance(t, types.Integer) for t in (fn, a, b)):
        return None
    sig = types.void(fn, a, b)

    def codegen(context, builder, signature, args):
        f, x, y = args
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p])
        fp = builder.inttoptr(f, fnty.as_pointer())
        builder.call(fp, [builder.inttoptr(x, i8p), builder.inttoptr(y, i8p)])
        return context.get_dummy_value()

    return sig, codegen


def address_table(arrays) -> np.ndarray:
    """int64 (2 n,): the data address and the size of each of the ``n`` arrays, in order
    (``f64_at(table, 2 k)`` / ``i32_at`` view array ``k``); ``ValueError`` naming one that is
    not a C-contiguous float64 or int32 array."""
    table = []
    for k, a in enumerate(arrays):
        if not isinstance(a, np.ndarray) or a.dtype not in (np.float64, np.int32) or not a.flags.c_contiguous:
            raise ValueError(
                f"arrays[{k}] = {a!r}: expected a C-contiguous float64 or int32 array (its memory "
                "is read by address)"
            )
        table += [a.ctypes.data, a.size]
    return np.array(table, dtype=np.int64)


_f64_pointer = pointer_intrinsic(types.float64)
_i32_pointer = pointer_intrinsic(types.int32)


@njit(cache=True)
def f64_at(table, k):
    """The float64 array at address ``table[k]`` of ``table[k + 1]`` elements (1-D)."""
    return carray(_f64_pointer(table[k]), table[k + 1])


@njit(cache=True)
def i32_at(table, k):
    """The int32 array at address ``table[k]`` of ``table[k + 1]`` elements (1-D)."""
    return carray(_i32_pointer(table[k]), table[k + 1])


_C_TYPES = {"mjtNum": ctypes.c_double, "int": ctypes.c_int}


@functools.cache
def _option_struct() -> type[ctypes.Structure]:
    """``mjOption`` as a ``ctypes.Structure``, its fields in the order and with the types
    that MuJoCo's own description of its C API gives (``mujoco.introspect.structs``, shipped
    with the bindings and generated from the same headers), so ``ctypes`` lays it out as
    the C compiler does."""
    from mujoco.introspect import ast_nodes, structs

    fields = []
    for f in structs.STRUCTS["mjOption"].fields:
        t = f.type
        if isinstance(t, ast_nodes.ValueType) and t.name in _C_TYPES:
            fields.append((f.name, _C_TYPES[t.name]))
        elif isinstance(t, ast_nodes.ArrayType) and t.inner_type.name in _C_TYPES and len(t.extents) == 1:
            fields.append((f.name, _C_TYPES[t.inner_type.name] * t.extents[0]))
        else:
            raise TypeError(f"mjOption.{f.name}: field type {t!r}: expected one of {sorted(_C_TYPES)}")
    return type("mjOption", (ctypes.Structure,), {"_fields_": fields})


def disableflags_view(model: mujoco.MjModel):
    """A writable (1,) int32 array over ``model.opt.disableflags`` (for compiled code to
    switch sensors off between readings).

    ``model.opt.gravity`` is a numpy view into the model's ``mjOption`` (the bindings give
    array fields as views of the struct's memory); ``disableflags`` lies at its offset in
    ``mjOption`` (:func:`_option_struct`) from it. Refuses (``RuntimeError``) where the
    binding's value does not follow a write through the view: a layout that is not the
    description's."""
    import numpy as np

    opt = model.opt
    if opt.gravity.dtype != np.float64:  # mjtNum is double unless MuJoCo is built with mjUSESINGLE
        raise RuntimeError(f"mjOption.gravity has dtype {opt.gravity.dtype}: expected float64 (mjtNum)")
    option = _option_struct()
    address = opt.gravity.ctypes.data - option.gravity.offset + option.disableflags.offset
    view = np.ctypeslib.as_array((ctypes.c_int32 * 1).from_address(address))
    saved, found = opt.disableflags, int(view[0])
    agrees = found == saved
    if agrees:  # and a write through the view is what the bindings read
        try:
            view[0] = saved ^ 1
            agrees = opt.disableflags == saved ^ 1
        finally:
            view[0] = found
            opt.disableflags = saved
    if not agrees:
        raise RuntimeError(
            "model.opt.disableflags is not where mujoco.introspect's mjOption puts it "
            f"(mujoco {mujoco.__version__}): the bindings and their description disagree"
        )
    return view
