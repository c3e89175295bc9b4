"""MuJoCo's C API from compiled code: ``mj_step`` called inside numba kernels, so that the
4.5 kHz leg loop runs several physics steps without returning to Python.

``MJ_STEP`` is the address of ``mj_step`` in the ``libmujoco`` that the ``mujoco`` Python
bindings load (0 where it cannot be found: the simulator then steps from Python), and
``c_call2(fn, a, b)`` calls a C function ``void fn(void*, void*)`` at that address from a
numba kernel, here ``mj_step(model, data)`` with ``MjModel._address`` and
``MjData._address``. The address is an argument, not a constant of the compiled code, so
the kernels stay in numba's on-disk cache.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


def _mj_step_address() -> int:
    if os.environ.get("CHEETAH3_PYTHON_PHYSICS_LOOP"):
        return 0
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
"""Address of ``mj_step`` (0: unavailable; set ``CHEETAH3_PYTHON_PHYSICS_LOOP=1`` to force
the Python loop)."""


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


def disableflags_view(model: mujoco.MjModel):
    """A writable (1,) int32 array over ``model.opt.disableflags`` (for compiled code to
    switch sensors off between readings), or None where it cannot be located.

    The field is found next to ``opt.gravity`` (a numpy view into the model) by writing two
    marker values through the bindings and reading them back; the original value is kept."""
    import numpy as np

    opt = model.opt
    g = opt.gravity
    if not isinstance(g, np.ndarray) or g.base is None:
        return None
    base = g.__array_interface__["data"][0]
    window = (ctypes.c_int32 * 256).from_address(base - 256)  # 256 bytes before it, 768 after
    saved = opt.disableflags
    try:
        found = None
        for marker in (0x2A5A5A5, 0x1B4B4B4):
            opt.disableflags = marker
            hits = [i for i in range(256) if window[i] == marker]
            hits2 = [
                i for i in range(256) if (ctypes.c_int32 * 1).from_address(base - 256 + 4 * i)[0] == marker
            ]
            found = hits if found is None else [i for i in found if i in hits and i in hits2]
        if not found or len(found) != 1:
            return None
        view = np.frombuffer((ctypes.c_int32 * 1).from_address(base - 256 + 4 * found[0]), dtype=np.int32)
    finally:
        opt.disableflags = saved
    view.flags.writeable = True
    view[0] = saved
    if opt.disableflags != saved:
        return None
    view[0] = saved | 1
    ok = opt.disableflags == saved | 1
    view[0] = saved
    return view if ok else None
