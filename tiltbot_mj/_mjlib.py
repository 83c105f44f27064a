"""MuJoCo's C functions callable from the package's numba kernels.

The mujoco wheel ships its library (``libmujoco.so.*``) next to the Python package. Loading
it into LLVM's symbol table lets compiled code call MuJoCo's public C API directly, without a
Python round trip: the kernels take the model and data as their C addresses
(``MjModel._address``, ``MjData._address``) and arrays as theirs (``a.ctypes.data``). The
functions are the ones the Python bindings call, on the same structures, so the numbers are
the same bit for bit (the tests compare them).

MuJoCo's warnings reach the handler installed from Python (``mujoco.set_mju_user_warning``)
as from the bindings: compiled code holds the GIL. A MuJoCo *error* (``mju_error``, a bug or
an exhausted arena that MuJoCo cannot continue from) cannot unwind through compiled code;
the bindings raise it as ``mujoco.FatalError``, here it ends the process.

``AVAILABLE`` is False where the library cannot be found or loaded (another platform's
wheel layout); callers then keep their Python path. Cached compiled code refers to the
symbols by name, so this module is imported (and the library loaded) before any kernel that
uses them.

Signatures (``mujoco.h``), pointers passed as ``intp``::

    void mj_step1(const mjModel* m, mjData* d);
    void mj_step2(const mjModel* m, mjData* d);
    void mj_forward(const mjModel* m, mjData* d);
    void mj_rnePostConstraint(const mjModel* m, mjData* d);
    void mj_kinematics(const mjModel* m, mjData* d);
    void mj_comPos(const mjModel* m, mjData* d);
    void mj_makeM(const mjModel* m, mjData* d);
    void mj_comVel(const mjModel* m, mjData* d);
    void mj_rne(const mjModel* m, mjData* d, int flg_acc, mjtNum* result);
    void mj_fullM(const mjModel* m, const mjData* d, mjtNum* dst);
"""

from __future__ import annotations

import glob
import os

import mujoco
from llvmlite import binding
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _load() -> bool:
    here = os.path.dirname(mujoco.__file__)
    for path in sorted(glob.glob(os.path.join(here, "libmujoco.so*"))):
        try:
            binding.load_library_permanently(path)
        except RuntimeError:
            continue
        return binding.address_of_symbol("mj_kinematics") is not None
    return False


AVAILABLE = _load()

_MD = types.void(types.intp, types.intp)
mj_step1 = types.ExternalFunction("mj_step1", _MD)
mj_step2 = types.ExternalFunction("mj_step2", _MD)
mj_forward = types.ExternalFunction("mj_forward", _MD)
mj_rnePostConstraint = types.ExternalFunction("mj_rnePostConstraint", _MD)
mj_kinematics = types.ExternalFunction("mj_kinematics", _MD)
mj_comPos = types.ExternalFunction("mj_comPos", _MD)
mj_makeM = types.ExternalFunction("mj_makeM", _MD)
mj_comVel = types.ExternalFunction("mj_comVel", _MD)
mj_rne = types.ExternalFunction(
    "mj_rne", types.void(types.intp, types.intp, types.intc, types.intp)
)
mj_fullM = types.ExternalFunction("mj_fullM", types.void(types.intp, types.intp, types.intp))


@intrinsic
def address_as_pointer(typingctx, addr):
    """The integer ``addr`` as a ``void*``, for ``numba.carray(address_as_pointer(a), shape,
    dtype)``: a compiled view of an array known by its address (an MjData's buffers, which
    MuJoCo allocates once per MjData, or arrays the caller keeps alive during the call)."""
    sig = types.voidptr(types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return sig, codegen
